# Issue 34, criterion 4: the full dragon (dragon_vrip.ply.gz and its floor) baked at
# N = 128, one ray per texel (visibility bits), in 8 shards on the one-node Slurm
# cluster (scripts/slurm/cluster.sh, as root), then exported with the coded model
# trained at 128 on bull and homer (docs/results/data-path-128.md, "Training at 128"), pretrained
# (the fine-tuning refit at 128 streams all 441,741 rows some 15 times; it was
# stopped after 12 minutes), and evaluated; every step's wall time and peak memory
# (/usr/bin/time) into $D/full_dragon.md.
set -euo pipefail
cd "$(dirname "$0")/../../.."; D=target/research/n128; A=${NBF_ASSETS:-../shared/assets}
NBF=$(realpath "${NBF:-target/release/nbf}"); MODEL=${MODEL:-$D/runs/small2/model.ckpt}
out=$(realpath $D)/full_dragon; mkdir -p "$out"
[ -f "$MODEL" ] || $NBF train --config trainer/configs/coded.toml --transfer $D/train/{bull,homer}.bake \
  --envs $D/train_real.envs --out "$(dirname "$MODEL")"
# Every task of the farm timed: a wrapper the sbatch scripts run as $NBF.
printf '#!/bin/sh\nexec /usr/bin/time -f "%%C: %%e s, %%M KB peak" %s "$@"\n' "$NBF" >"$out/nbf-timed"
chmod +x "$out/nbf-timed"
scripts/slurm/cluster.sh
start=$(date +%s)
NBF=$out/nbf-timed scripts/slurm/bake.sh --shards 8 --out "$out/dragon.bake" \
  --sbatch "--cpus-per-task=$(nproc) --mem=4G" -- --mesh "$(realpath $A/meshes/dragon_vrip.ply.gz)" --floor \
  --res 128 --rays-per-texel 1
echo "farm bake and merge: $(($(date +%s) - start)) s" | tee "$out/full_dragon.md"
grep -h "KB peak" "$out"/dragon.bake.shards/logs/* | sed 's/^.*: \([0-9.]* s\)/\1/' | tee -a "$out/full_dragon.md"
MAPS=("$A/env/train/pmndrs_sunset.exr" "$A/env/train/pmndrs_city.exr")
/usr/bin/time -f "export --pretrained: %e s, %M KB peak" -a -o "$out/full_dragon.md" \
  $NBF export --pretrained --model "$MODEL" --scene "$out/dragon.bake" --out "$out/dragon.nbf"
/usr/bin/time -f "eval: %e s, %M KB peak" -a -o "$out/full_dragon.md" \
  $NBF eval --scene "$out/dragon.bake" --maps "${MAPS[@]}" --blob "nbf=$out/dragon.nbf" --out "$out/eval"
cat "$out/full_dragon.md"
