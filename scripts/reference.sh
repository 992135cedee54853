#!/usr/bin/env bash
# The reference experiment, end to end, at N = 128 (NBF_REFERENCE_RES=32: the run at
# N = 32 of the earlier results): bake the training objects (the 8 of the reference
# and the 22 of meshes/extra) and the unseen dragon, prepare the environment maps,
# train nbf's recipe (trainer/configs/coded.toml), its neural recipe (neural.toml),
# its previous linear recipe (linear.toml) and the paper's networks (networks.toml),
# export blobs for the dragon (nbf's recipes also fine-tuned on the dragon), evaluate
# them against SH, PCA and CPCA (fitted on the training bakes and on the dragon) under
# every test map and under a time-of-day sweep of `nbf sky`, and, at 128, the truth
# averaged down to N = 32 and 64 (`nbf downsample`: what a perfect code there
# reaches). Needs ../shared/assets. Writes the run into target/reference/n128/
# (target/reference/ at 32) and the figures into docs/results/n128/ (docs/results/);
# the wall time of every step goes to times.txt there. Every step whose output exists
# is kept (delete the run's folder to start over), so a stopped run goes on.
# NBF_REFERENCE_PAPER=0: without the paper's networks and the linear recipe.
# At 128 what the 90 minutes of issue 34 do not hold is left out: the 8-object rows,
# the shared modes and the ablations (NBF_REFERENCE_ALL=1 runs them), the second seed
# of the truth (docs/research/n128/truth.sh measures it: 0.14 under env/test), and
# the networks train on fewer images and epochs (below).
set -euo pipefail
cd "$(dirname "$0")/.."
A=${NBF_ASSETS:-../shared/assets}
if [ ! -d "$A/meshes" ]; then
  echo "reference experiment: $A is missing (set NBF_ASSETS); nothing to do" >&2
  exit 1
fi
# The contact sheets are halved at the end (scripts/halve_sheets.py): a missing
# Pillow fails before the hour of work, not after it.
if ! python3 -c 'import PIL' 2>/dev/null; then
  echo "reference experiment: python3 with Pillow is needed (pip install pillow matplotlib)" >&2
  exit 1
fi
RES=${NBF_REFERENCE_RES:-128}
case $RES in
  128)
    R=target/reference/n128 OUT=docs/results/n128
    # Training objects: one ray per texel, stored as visibility bits.
    RAYS="--rays-per-texel 1"
    # The test scene is both what the methods encode and the ground truth: the
    # adaptive bake, 32 more rays in every texel on a shadow edge or the horizon
    # (converged: two seeds 0.14 apart under env/test, docs/RESULTS.md).
    TRUTH="--rays-per-texel 1 --edge-rays 32"
    # The coded and neural recipes fit on 65,536 of the 30 objects' 310,020 training
    # images (472 s instead of 1,902 s for the coded one, the same held-out error:
    # docs/results/data-path-128.md, "Training at 128"); the networks on 32,768, with fewer epochs
    # (one of the paper's autoencoder epochs on 19,322 images takes 48 s at 128).
    SAMPLE="--max-training-images 65536"
    NET_SAMPLE="--max-training-images 32768"
    PAPER_EPOCHS="--epochs 2 --dpi-epochs 4"
    LINEAR_EPOCHS="--dpi-epochs 4"
    ALL=${NBF_REFERENCE_ALL:-0}
    ;;
  32)
    R=target/reference OUT=docs/results
    RAYS="--rays-per-texel 2"
    # Two bakes of 64 rays per texel with different seeds differ by less than 0.3
    # mean 8-bit RMSE under the test maps (the row "second bake" measures it).
    TRUTH="--rays-per-texel 64"
    # The networks train on at most 150,000 transfer images (the 8 objects' training
    # split, 143,768, whole; a sample of the 30 objects' 310,000), so that 30 objects
    # take the time of 8.
    # nbf's coded and neural recipes take every image.
    NET_SAMPLE="--max-training-images 150000" SAMPLE="" PAPER_EPOCHS="" LINEAR_EPOCHS=""
    ALL=1
    ;;
  *) echo "reference experiment: NBF_REFERENCE_RES must be 128 or 32, not $RES" >&2; exit 1 ;;
esac
mkdir -p "$R"
if [ ! -f "$R/times.txt" ]; then
  # A fresh run: its figures replace the last run's (at 32, beside those at 128).
  mkdir -p "$OUT"
  find "$OUT" -mindepth 1 -maxdepth 1 ! -name n128 -exec rm -rf {} +
fi
mkdir -p "$OUT"
cargo build --release -p nbf-trainer
NBF=target/release/nbf
echo "run of $(date -u '+%Y-%m-%d %H:%M') UTC at N = $RES" >>"$R/times.txt"
# step NAME OUTPUT COMMAND...: runs COMMAND and lists its wall time and peak memory
# (GNU time's largest resident set of any one process, when /usr/bin/time is there),
# unless OUTPUT is there from an earlier run (a resumed step's time counts what it redid).
step() {
  local name=$1 output=$2 peak=""
  shift 2
  if [ -e "$output" ]; then echo "$name: kept $output"; return; fi
  local start=$SECONDS
  if [ -x /usr/bin/time ]; then
    /usr/bin/time -f %M -o "$R/.peak" "$@"
    peak=", peak $(($(tail -1 "$R/.peak") / 1024)) MiB"
  else
    "$@"
  fi
  echo "$name: $((SECONDS - start)) s$peak" | tee -a "$R/times.txt"
}
bake() { [ -f "$2" ] || $NBF bake --mesh "$1" --floor --res $RES $3 --seed "${4:-0}" --out "$2"; }
EXTRA_MESHES=$(cd "$A/meshes/extra" && ls *.off.gz | sed 's/\.off\.gz$//')
LAST_EXTRA=$(echo $EXTRA_MESHES | tr ' ' '\n' | tail -1)
step "bake training objects" "$R/man.bake" bash -c "
  $(declare -f bake); NBF=$NBF; RES=$RES
  bake $A/meshes/bunny.obj.gz $R/bunny.bake '$RAYS'
  for m in bull camel lion homer bear diplodocus man; do bake $A/meshes/\$m.off.gz $R/\$m.bake '$RAYS'; done"
# 22 more training objects (meshes/extra, CGAL's demo data): the 30-object rows.
step "bake extra training objects" "$R/x_$LAST_EXTRA.bake" bash -c "
  $(declare -f bake); NBF=$NBF; RES=$RES
  for m in $(echo $EXTRA_MESHES); do bake $A/meshes/extra/\$m.off.gz $R/x_\$m.bake '$RAYS'; done"
DRAGON=$A/meshes/dragon_vrip_res2.ply.gz
step "bake dragon (the truth: $TRUTH)" "$R/dragon.bake" $NBF bake --mesh "$DRAGON" --floor --res $RES $TRUTH --out "$R/dragon.bake"
BAKE_ROWS=()
if [ $RES = 32 ]; then
  step "bake dragon again (seed 1)" "$R/dragon_seed1.bake" $NBF bake --mesh "$DRAGON" --floor --res $RES $TRUTH --seed 1 --out "$R/dragon_seed1.bake"
  step "bake dragon ($RAYS)" "$R/dragon_rays2.bake" $NBF bake --mesh "$DRAGON" --floor --res $RES $RAYS --out "$R/dragon_rays2.bake"
  BAKE_ROWS=("second bake (64 rays, seed 1)=$R/dragon_seed1.bake" "bake of 2 rays (the old reference)=$R/dragon_rays2.bake")
else
  # The truth at lower resolutions, from the same rays, integrated exactly.
  for n in 32 64; do
    step "the truth averaged down to N = $n" "$R/dragon_n$n.bake" $NBF downsample --bake "$R/dragon.bake" --res $n --out "$R/dragon_n$n.bake"
    BAKE_ROWS+=("the truth at N = $n=$R/dragon_n$n.bake")
  done
fi
PAPER=${NBF_REFERENCE_PAPER:-1}
[ "$PAPER" = 1 ] && step "environment maps (networks: half with a synthetic sun)" "$R/train.envs" \
  $NBF envs --in "$A/env/train" --res $RES --rotations 64 --seed 1 --sun-fraction 0.5 --out "$R/train.envs"
step "environment maps (nbf: as they are)" "$R/train_real.envs" \
  $NBF envs --in "$A/env/train" --res $RES --rotations 64 --seed 1 --out "$R/train_real.envs"
TRAIN="$R/bunny.bake $R/bull.bake $R/camel.bake $R/lion.bake $R/homer.bake $R/bear.bake $R/diplodocus.bake $R/man.bake"
EXTRA=$(for m in $EXTRA_MESHES; do printf '%s ' "$R/x_$m.bake"; done)
REAL="--envs $R/train_real.envs"
# train RUN CONFIG ARGS...: trains trainer/configs/CONFIG.toml into $R/RUN.
train() {
  local run=$1 config=$2
  shift 2
  step "train $run" "$R/$run/model.ckpt" $NBF train --config trainer/configs/$config.toml "$@" --out "$R/$run"
}
# export RUN BLOB ARGS...: the dragon's blob from $R/RUN's model.
export_blob() {
  local run=$1 blob=$2
  shift 2
  step "export $blob" "$R/dragon_$blob.nbf" $NBF export --model "$R/$run/model.ckpt" --scene "$R/dragon.bake" "$@" --out "$R/dragon_$blob.nbf"
}
# The paper's networks and the linear recipe, on 8 objects (both modes) and on 30;
# NBF_REFERENCE_PAPER=0 skips them, as the run of issue 22 did.
PAPER_BLOBS=()
for recipe in paper linear; do
  [ "$PAPER" = 1 ] || break
  if [ $recipe = paper ]; then shared="paper networks, shared (Xu et al.)" separate="paper networks, separate (the paper)" name="paper networks" epochs=$PAPER_EPOCHS
  else shared="nbf linear recipe, shared" separate="nbf linear recipe, separate" name="nbf linear recipe" epochs=$LINEAR_EPOCHS; fi
  if [ "$ALL" = 1 ]; then
    for mode in separate shared; do
      train ${recipe}_$mode $recipe --mode $mode $NET_SAMPLE $epochs --transfer $TRAIN --envs $R/train.envs
      export_blob ${recipe}_$mode ${recipe}_$mode
    done
    PAPER_BLOBS+=("$shared=$R/dragon_${recipe}_shared.nbf" "$separate=$R/dragon_${recipe}_separate.nbf")
  fi
  # Separate mode on all 30 objects (shared mode, which loses to it on 8, is not
  # repeated: the hour of the whole experiment would not hold it).
  train ${recipe}_separate_30 $recipe $NET_SAMPLE $epochs --transfer $TRAIN $EXTRA --envs $R/train.envs
  export_blob ${recipe}_separate_30 ${recipe}_separate_30
  PAPER_BLOBS+=("$name, separate, 30 objects=$R/dragon_${recipe}_separate_30.nbf")
done
# nbf's coded and neural recipes on 8 (with NBF_REFERENCE_ALL) and on 30 objects,
# pretrained (the model shared by every object) and fine-tuned on the dragon (what
# `nbf export` writes by default).
NBF_BLOBS=()
for objects in 8 30; do
  if [ $objects = 8 ]; then
    [ "$ALL" = 1 ] || continue
    transfer="--transfer $TRAIN" suffix=""
  else transfer="--transfer $TRAIN $EXTRA" suffix=_30; fi
  train nbf$suffix reference $SAMPLE $transfer $REAL
  export_blob nbf$suffix nbf$suffix --pretrained
  train neural$suffix neural $SAMPLE $transfer $REAL
  export_blob neural$suffix neural$suffix --pretrained
  NBF_BLOBS+=("nbf neural, pretrained, $objects objects=$R/dragon_neural$suffix.nbf" "nbf, pretrained, $objects objects=$R/dragon_nbf$suffix.nbf")
done
# Fine-tuned: from the 30-object models, which win on held-out training objects
# (docs/RESULTS.md).
export_blob nbf_30 nbf_fine_tuned --fine-tune
export_blob neural_30 neural_fine_tuned --fine-tune
NBF_BLOBS+=("nbf neural, fine-tuned on the dragon=$R/dragon_neural_fine_tuned.nbf" "nbf, fine-tuned on the dragon=$R/dragon_nbf_fine_tuned.nbf")
SWEEP_BLOBS=("${NBF_BLOBS[@]}")
# The neural recipe in shared mode and without its nonlinear layers (no decoder
# epochs: the linear model it starts from).
if [ "$ALL" = 1 ]; then
  train neural_shared_30 neural --mode shared $SAMPLE --transfer $TRAIN $EXTRA $REAL
  export_blob neural_shared_30 neural_shared_30 --pretrained
  train neural_linear_30 neural --dpi-epochs 0 $SAMPLE --transfer $TRAIN $EXTRA $REAL
  export_blob neural_linear_30 neural_linear_30 --pretrained
  export_blob neural_linear_30 neural_linear_fine_tuned --fine-tune --decoder-steps 0
  NBF_BLOBS+=("nbf neural, shared, pretrained, 30 objects=$R/dragon_neural_shared_30.nbf"
    "nbf neural without its nonlinear layers, pretrained, 30 objects=$R/dragon_neural_linear_30.nbf"
    "nbf neural without its nonlinear layers, fine-tuned=$R/dragon_neural_linear_fine_tuned.nbf")
fi
# CPCA: 16 clusters for the training fit and 8 for the scene fit, chosen on held-out
# training objects (docs/results/trainer.md, "How nbf's recipe was chosen"); 8 clusters of f16
# bases are the 1 MiB an object's own fit may take at N = 32. At 128 the baselines
# are fitted on all 30 objects (at 32 on the 8, and on 30 in baselines_30).
if [ $RES = 128 ]; then PCA_TRAIN="$TRAIN $EXTRA"; else PCA_TRAIN=$TRAIN; fi
# The fits are kept in $R/fits: every eval after the first takes them from there.
BASELINES=(--pca-int8-k 64 --cpca 16x63 --pca-train $PCA_TRAIN --scene-pca-int8-k 64 --scene-cpca 8x63 --fits "$R/fits")
VIEW=(--width 384 --height 384 --sheet-only)
step "eval" "$OUT/results.md" $NBF eval --scene "$R/dragon.bake" --maps "$A/env/test" \
  --pca-k 16,32,64 "${BASELINES[@]}" \
  --blob ${PAPER_BLOBS[@]+"${PAPER_BLOBS[@]}"} "${NBF_BLOBS[@]}" \
  ${BAKE_ROWS[@]+--bake "${BAKE_ROWS[@]}"} --frame object "${VIEW[@]}" --out "$OUT"
if [ $RES = 32 ]; then
  # The linear baselines fitted on all 30 objects too: what the 30-object rows compare with.
  step "eval, baselines fitted on 30 objects" "$OUT/baselines_30/results.md" $NBF eval --scene "$R/dragon.bake" --maps "$A/env/test" \
    --sh-orders --pca-k --pca-int8-k 64 --cpca 16x63 --pca-train $TRAIN $EXTRA \
    --fits "$R/fits_30" --frame object "${VIEW[@]}" --out "$OUT/baselines_30"
fi
# Time of day (issue 23): the dragon under 24 skies of `nbf sky`, never used for any
# choice; the per-elevation table and plot need python3 (and matplotlib for the plot).
# At 128 in the view of the dragon and its shadow too (sweep_shadow).
step "skies of the time-of-day sweep" "$R/sweep" $NBF sky --elevations 2,5,10,20,40,70 --azimuths 0,90,180,270 --out "$R/sweep"
FRAMES=object
[ $RES = 128 ] && FRAMES="shadow object"
for frame in $FRAMES; do
  sweep=$OUT/sweep
  [ $frame = shadow ] && sweep=$OUT/sweep_shadow
  step "eval under the time-of-day sweep, $frame view" "$sweep/results.md" $NBF eval --scene "$R/dragon.bake" --maps "$R/sweep" \
    --sh-orders 8 --pca-k "${BASELINES[@]}" --blob "${SWEEP_BLOBS[@]}" \
    ${BAKE_ROWS[@]+--bake "${BAKE_ROWS[@]}"} --frame $frame "${VIEW[@]}" --out "$sweep"
  # The contact sheets of one low and one high sun are kept.
  find "$sweep" -name sheet.png ! -path '*/sky-e2-a90-t3/*' ! -path '*/sky-e70-a90-t3/*' -delete
  find "$sweep" -type d -empty -delete
  python3 scripts/sweep_summary.py "$sweep/results.json" "$sweep/elevation.png" >"$sweep/elevation.md"
done
# The sheets are scored at 384 x 384 per image and kept at half that (Pillow).
python3 scripts/halve_sheets.py "$OUT"
cat "$R/times.txt"
