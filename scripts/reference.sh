#!/usr/bin/env bash
# The reference experiment, end to end: bake the training objects (the 8 of the
# reference and the 22 of meshes/extra) and the unseen dragon, prepare the
# environment maps, train nbf's recipe (trainer/configs/reference.toml), its neural
# recipe (neural.toml, both modes, and without its nonlinear layers), its previous
# linear recipe (linear.toml) and the paper's networks (paper.toml, both modes), on
# the 8 objects and on all 30, export blobs for the dragon (nbf's recipes also
# fine-tuned on the dragon), evaluate them against SH, PCA and CPCA under every test
# map and under a time-of-day sweep of `nbf sky`. Needs
# ../shared/assets. Writes the run into target/reference/ and the figures into
# docs/results/; the wall time of every step goes to target/reference/times.txt.
# Existing bakes are kept (delete target/reference to start over).
# NBF_REFERENCE_PAPER=0: without the paper's networks and the linear recipe.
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
# 22 more training objects (meshes/extra, CGAL's demo data): the 30-object rows.
EXTRA_MESHES=$(cd "$A/meshes/extra" && ls *.off.gz | sed 's/\.off\.gz$//')
timed "bake extra training objects" bash -c "
  $(declare -f bake); NBF=$NBF; RES=$RES
  for m in $(echo $EXTRA_MESHES); do bake $A/meshes/extra/\$m.off.gz $R/x_\$m.bake $RAYS; done"
timed "bake dragon (test, $TRUTH_RAYS rays)" bake "$A/meshes/dragon_vrip_res2.ply.gz" "$R/dragon.bake" $TRUTH_RAYS
timed "bake dragon again (seed 1)" bake "$A/meshes/dragon_vrip_res2.ply.gz" "$R/dragon_seed1.bake" $TRUTH_RAYS 1
timed "bake dragon ($RAYS rays)" bake "$A/meshes/dragon_vrip_res2.ply.gz" "$R/dragon_rays$RAYS.bake" $RAYS
timed "environment maps (networks: half with a synthetic sun)" $NBF envs --in "$A/env/train" --res $RES --rotations 64 --seed 1 --sun-fraction 0.5 --out "$R/train.envs"
timed "environment maps (nbf: as they are)" $NBF envs --in "$A/env/train" --res $RES --rotations 64 --seed 1 --out "$R/train_real.envs"
TRAIN="$R/bunny.bake $R/bull.bake $R/camel.bake $R/lion.bake $R/homer.bake $R/bear.bake $R/diplodocus.bake $R/man.bake"
EXTRA=$(for m in $EXTRA_MESHES; do printf '%s ' "$R/x_$m.bake"; done)
# The networks train on at most 150,000 transfer images (the 8 objects' training
# split, 143,768, whole; a sample of the 30 objects' 310,000), so that 30 objects
# take the time of 8.
SAMPLE="--max-training-images 150000"
# The paper's networks and the linear recipe, on 8 objects (both modes) and on 30;
# NBF_REFERENCE_PAPER=0 skips them (about 45 minutes), as the run of issue 22 did.
PAPER_BLOBS=()
for recipe in paper linear; do
  [ "${NBF_REFERENCE_PAPER:-1}" = 0 ] && break
  if [ $recipe = paper ]; then shared="paper networks, shared (Xu et al.)" separate="paper networks, separate (the paper)" name="paper networks"
  else shared="nbf linear recipe, shared" separate="nbf linear recipe, separate" name="nbf linear recipe"; fi
  PAPER_BLOBS+=("$shared=$R/dragon_${recipe}_shared.nbf" "$separate=$R/dragon_${recipe}_separate.nbf"
    "$name, separate, 30 objects=$R/dragon_${recipe}_separate_30.nbf")
  for mode in separate shared; do
    run=${recipe}_$mode
    timed "train $run" $NBF train --config trainer/configs/$recipe.toml --mode $mode $SAMPLE --out "$R/$run"
    timed "export $run" $NBF export --model "$R/$run/model.ckpt" --scene "$R/dragon.bake" --out "$R/dragon_$run.nbf"
  done
  # Separate mode on all 30 objects (shared mode, which loses to it on 8, is not
  # repeated: the hour of the whole experiment would not hold it).
  run=${recipe}_separate_30
  timed "train $run" $NBF train --config trainer/configs/$recipe.toml $SAMPLE --transfer $TRAIN $EXTRA --out "$R/$run"
  timed "export $run" $NBF export --model "$R/$run/model.ckpt" --scene "$R/dragon.bake" --out "$R/dragon_$run.nbf"
done
# nbf's coded and neural recipes on 8 and on 30 objects, pretrained (the model shared
# by every object) and fine-tuned on the dragon (what `nbf export` writes by
# default); the neural recipe also in shared mode, and without its nonlinear layers
# (no decoder epochs: the linear model it starts from).
for objects in 8 30; do
  transfer=""
  suffix=""
  if [ $objects = 30 ]; then transfer="--transfer $TRAIN $EXTRA"; suffix=_30; fi
  timed "train nbf ($objects objects)" $NBF train --config trainer/configs/reference.toml $transfer --out "$R/nbf$suffix"
  timed "export nbf ($objects objects), pretrained" $NBF export --model "$R/nbf$suffix/model.ckpt" --scene "$R/dragon.bake" --pretrained --out "$R/dragon_nbf$suffix.nbf"
  timed "train neural ($objects objects)" $NBF train --config trainer/configs/neural.toml $transfer --out "$R/neural$suffix"
  timed "export neural ($objects objects), pretrained" $NBF export --model "$R/neural$suffix/model.ckpt" --scene "$R/dragon.bake" --pretrained --out "$R/dragon_neural$suffix.nbf"
done
# Fine-tuned and the ablations: from the 30-object models, which win on held-out
# training objects (docs/RESULTS.md).
timed "export nbf, fine-tuned on the dragon" $NBF export --model "$R/nbf_30/model.ckpt" --scene "$R/dragon.bake" --fine-tune --out "$R/dragon_nbf_fine_tuned.nbf"
timed "export neural, fine-tuned on the dragon" $NBF export --model "$R/neural_30/model.ckpt" --scene "$R/dragon.bake" --fine-tune --out "$R/dragon_neural_fine_tuned.nbf"
timed "train neural, shared (30 objects)" $NBF train --config trainer/configs/neural.toml --mode shared --transfer $TRAIN $EXTRA --out "$R/neural_shared_30"
timed "export neural, shared, pretrained" $NBF export --model "$R/neural_shared_30/model.ckpt" --scene "$R/dragon.bake" --pretrained --out "$R/dragon_neural_shared_30.nbf"
timed "train neural without its nonlinear layers (30 objects)" $NBF train --config trainer/configs/neural.toml --dpi-epochs 0 --transfer $TRAIN $EXTRA --out "$R/neural_linear_30"
timed "export neural without its nonlinear layers, pretrained" $NBF export --model "$R/neural_linear_30/model.ckpt" --scene "$R/dragon.bake" --pretrained --out "$R/dragon_neural_linear_30.nbf"
timed "export neural without its nonlinear layers, fine-tuned" $NBF export --model "$R/neural_linear_30/model.ckpt" --scene "$R/dragon.bake" --fine-tune --decoder-steps 0 --out "$R/dragon_neural_linear_fine_tuned.nbf"
# CPCA: 16 clusters for the training fit and 8 for the scene fit, chosen on held-out
# training objects (docs/RESULTS.md, "How nbf's recipe was chosen"); 8 clusters of f16 bases are the 1 MiB an
# object's own fit may take.
timed "eval" $NBF eval --scene "$R/dragon.bake" --maps "$A/env/test" \
  --pca-k 16,32,64 --pca-int8-k 64 --cpca 16x63 --pca-train $TRAIN \
  --scene-pca-int8-k 64 --scene-cpca 8x63 \
  --blob ${PAPER_BLOBS[@]+"${PAPER_BLOBS[@]}"} \
  "nbf neural, shared, pretrained, 30 objects=$R/dragon_neural_shared_30.nbf" \
  "nbf neural, pretrained, 8 objects=$R/dragon_neural.nbf" "nbf neural, pretrained, 30 objects=$R/dragon_neural_30.nbf" \
  "nbf neural without its nonlinear layers, pretrained, 30 objects=$R/dragon_neural_linear_30.nbf" \
  "nbf neural, fine-tuned on the dragon=$R/dragon_neural_fine_tuned.nbf" \
  "nbf neural without its nonlinear layers, fine-tuned=$R/dragon_neural_linear_fine_tuned.nbf" \
  "nbf, pretrained, 8 objects=$R/dragon_nbf.nbf" "nbf, pretrained, 30 objects=$R/dragon_nbf_30.nbf" \
  "nbf, fine-tuned on the dragon=$R/dragon_nbf_fine_tuned.nbf" \
  --bake "second bake ($TRUTH_RAYS rays, seed 1)=$R/dragon_seed1.bake" "bake of $RAYS rays (the old reference)=$R/dragon_rays$RAYS.bake" \
  --frame object --width 384 --height 384 --sheet-only --out docs/results
# The linear baselines fitted on all 30 objects too: what the 30-object rows compare with.
timed "eval, baselines fitted on 30 objects" $NBF eval --scene "$R/dragon.bake" --maps "$A/env/test" \
  --sh-orders --pca-k --pca-int8-k 64 --cpca 16x63 --pca-train $TRAIN $EXTRA \
  --frame object --width 384 --height 384 --sheet-only --out docs/results/baselines_30
# Time of day (issue 23): the dragon under 24 skies of `nbf sky`, never used for any
# choice; the per-elevation table and plot need python3 (and matplotlib for the plot).
timed "skies of the time-of-day sweep" $NBF sky --elevations 2,5,10,20,40,70 --azimuths 0,90,180,270 --out "$R/sweep"
timed "eval under the time-of-day sweep" $NBF eval --scene "$R/dragon.bake" --maps "$R/sweep" \
  --sh-orders 8 --pca-k --pca-int8-k 64 --cpca 16x63 --pca-train $TRAIN --scene-pca-int8-k 64 --scene-cpca 8x63 \
  --blob "nbf neural, pretrained, 30 objects=$R/dragon_neural_30.nbf" "nbf neural, fine-tuned on the dragon=$R/dragon_neural_fine_tuned.nbf" \
  "nbf, pretrained, 8 objects=$R/dragon_nbf.nbf" "nbf, pretrained, 30 objects=$R/dragon_nbf_30.nbf" "nbf, fine-tuned on the dragon=$R/dragon_nbf_fine_tuned.nbf" \
  --frame object --width 384 --height 384 --sheet-only --out docs/results/sweep
# The contact sheets of one low and one high sun are kept.
find docs/results/sweep -name sheet.png ! -path '*/sky-e2-a90-t3/*' ! -path '*/sky-e70-a90-t3/*' -delete
find docs/results/sweep -type d -empty -delete
python3 scripts/sweep_summary.py docs/results/sweep/results.json docs/results/sweep/elevation.png >docs/results/sweep/elevation.md
# The sheets are scored at 384 x 384 per image and kept at half that (Pillow).
python3 scripts/halve_sheets.py docs/results
cat "$R/times.txt"
