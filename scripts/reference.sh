#!/usr/bin/env bash
# The reference experiment, end to end: bake the training objects and the unseen
# dragon, prepare the environment maps, train nbf's recipe (trainer/configs/
# reference.toml), its previous linear recipe (linear.toml) and the paper's networks
# (paper.toml, both modes), export blobs for the dragon (nbf's also fine-tuned on the
# dragon), evaluate them against SH, PCA and CPCA under every test map. Needs
# ../shared/assets. Writes the run into target/reference/ and the figures into
# docs/results/; the wall time of every step goes to target/reference/times.txt.
# Existing bakes are kept (delete target/reference to start over).
set -euo pipefail
cd "$(dirname "$0")/.."
A=${NBF_ASSETS:-../shared/assets}
if [ ! -d "$A/meshes" ]; then
  echo "reference experiment: $A is missing (set NBF_ASSETS); nothing to do" >&2
  exit 1
fi
R=target/reference
rm -rf docs/results
mkdir -p "$R" docs/results
cargo build --release -p nbf-trainer
NBF=target/release/nbf
: >"$R/times.txt"
timed() {
  local name=$1
  shift
  local start=$SECONDS
  "$@"
  echo "$name: $((SECONDS - start)) s" | tee -a "$R/times.txt"
}
RES=32
# Training objects: 2 rays per texel (what the methods learn from).
RAYS=2
# The test scene is both what the methods encode and the ground truth, so it is
# baked until converged: two bakes of 64 rays per texel with different seeds differ
# by less than 0.3 mean 8-bit RMSE under the test maps (the row "second bake" of
# the table measures it in every run).
TRUTH_RAYS=64
bake() { [ -f "$2" ] || $NBF bake --mesh "$1" --floor --res $RES --rays-per-texel "$3" --seed "${4:-0}" --out "$2"; }
timed "bake training objects" bash -c "
  $(declare -f bake); NBF=$NBF; RES=$RES
  bake $A/meshes/bunny.obj.gz $R/bunny.bake $RAYS
  for m in bull camel lion homer bear diplodocus man; do bake $A/meshes/\$m.off.gz $R/\$m.bake $RAYS; done"
timed "bake dragon (test, $TRUTH_RAYS rays)" bake "$A/meshes/dragon_vrip_res2.ply.gz" "$R/dragon.bake" $TRUTH_RAYS
timed "bake dragon again (seed 1)" bake "$A/meshes/dragon_vrip_res2.ply.gz" "$R/dragon_seed1.bake" $TRUTH_RAYS 1
timed "bake dragon ($RAYS rays)" bake "$A/meshes/dragon_vrip_res2.ply.gz" "$R/dragon_rays$RAYS.bake" $RAYS
timed "environment maps (networks: half with a synthetic sun)" $NBF envs --in "$A/env/train" --res $RES --rotations 64 --seed 1 --sun-fraction 0.5 --out "$R/train.envs"
timed "environment maps (nbf: as they are)" $NBF envs --in "$A/env/train" --res $RES --rotations 64 --seed 1 --out "$R/train_real.envs"
for recipe in paper linear; do
  for mode in separate shared; do
    run=${recipe}_$mode
    timed "train $run" $NBF train --config trainer/configs/$recipe.toml --mode $mode --out "$R/$run"
    timed "export $run" $NBF export --model "$R/$run/model.ckpt" --scene "$R/dragon.bake" --out "$R/dragon_$run.nbf"
  done
done
timed "train nbf" $NBF train --config trainer/configs/reference.toml --out "$R/nbf"
timed "export nbf, pretrained" $NBF export --model "$R/nbf/model.ckpt" --scene "$R/dragon.bake" --pretrained --out "$R/dragon_nbf.nbf"
# What `nbf export` does by default with a coded model: fine-tune it on the scene.
timed "export nbf, fine-tuned on the dragon" $NBF export --model "$R/nbf/model.ckpt" --scene "$R/dragon.bake" --fine-tune --out "$R/dragon_nbf_fine_tuned.nbf"
TRAIN="$R/bunny.bake $R/bull.bake $R/camel.bake $R/lion.bake $R/homer.bake $R/bear.bake $R/diplodocus.bake $R/man.bake"
# CPCA: 16 clusters for the training fit and 8 for the scene fit, chosen on held-out
# training objects (docs/RESULTS.md, "How nbf's recipe was chosen"); 8 clusters of f16 bases are the 1 MiB an
# object's own fit may take.
timed "eval" $NBF eval --scene "$R/dragon.bake" --maps "$A/env/test" \
  --pca-k 16,32,64 --pca-int8-k 64 --cpca 16x63 --pca-train $TRAIN \
  --scene-pca-int8-k 64 --scene-cpca 8x63 \
  --blob "paper networks, shared (Xu et al.)=$R/dragon_paper_shared.nbf" \
  "paper networks, separate (the paper)=$R/dragon_paper_separate.nbf" \
  "nbf linear recipe, shared=$R/dragon_linear_shared.nbf" "nbf linear recipe, separate=$R/dragon_linear_separate.nbf" \
  "nbf, pretrained=$R/dragon_nbf.nbf" "nbf, fine-tuned on the dragon=$R/dragon_nbf_fine_tuned.nbf" \
  --bake "second bake ($TRUTH_RAYS rays, seed 1)=$R/dragon_seed1.bake" "bake of $RAYS rays (the old reference)=$R/dragon_rays$RAYS.bake" \
  --frame object --width 384 --height 384 --sheet-only --out docs/results
cat "$R/times.txt"
