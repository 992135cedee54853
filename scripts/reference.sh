#!/usr/bin/env bash
# The reference experiment, end to end: bake the training objects and the unseen
# dragon, prepare the environment maps, train both modes with the same budget, with
# nbf's recipe (trainer/configs/reference.toml) and with the paper's networks
# (trainer/configs/paper.toml), export blobs for the dragon, evaluate them
# against SH and PCA under every test map. Needs ../shared/assets. Writes the run
# into target/reference/ and the figures into docs/results/; the wall time of every
# step goes to target/reference/times.txt. Existing bakes are kept (delete
# target/reference to start over).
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
RAYS=2
bake() { [ -f "$2" ] || $NBF bake --mesh "$1" --floor --res $RES --rays-per-texel $RAYS --out "$2"; }
timed "bake training objects" bash -c "
  $(declare -f bake); NBF=$NBF; RES=$RES; RAYS=$RAYS
  bake $A/meshes/bunny.obj.gz $R/bunny.bake
  for m in bull camel lion homer bear diplodocus man; do bake $A/meshes/\$m.off.gz $R/\$m.bake; done"
timed "bake dragon (test)" bake "$A/meshes/dragon_vrip_res2.ply.gz" "$R/dragon.bake"
timed "environment maps" $NBF envs --in "$A/env/train" --res $RES --rotations 64 --seed 1 --sun-fraction 0.5 --out "$R/train.envs"
for recipe in paper reference; do
  for mode in separate shared; do
    run=${recipe}_$mode
    timed "train $run" $NBF train --config trainer/configs/$recipe.toml --mode $mode --out "$R/$run"
    timed "export $run" $NBF export --model "$R/$run/model.ckpt" --scene "$R/dragon.bake" --out "$R/dragon_$run.nbf"
  done
done
timed "eval" $NBF eval --scene "$R/dragon.bake" --envs "$A/env/test" \
  --blob "paper networks, shared (Xu et al.)=$R/dragon_paper_shared.nbf" \
  "paper networks, separate (the paper)=$R/dragon_paper_separate.nbf" \
  "nbf, shared=$R/dragon_reference_shared.nbf" "nbf, separate=$R/dragon_reference_separate.nbf" \
  --pca-train "$R"/bunny.bake "$R"/bull.bake "$R"/camel.bake "$R"/lion.bake "$R"/homer.bake "$R"/bear.bake "$R"/diplodocus.bake "$R"/man.bake \
  --width 160 --height 160 --sheet-only --out docs/results
cat "$R/times.txt"
