#!/usr/bin/env bash
# Issue 35, item 5 at N = 128: nbf's neural recipe (separate representation
# networks and a DPI network) against the same recipe in shared mode (Xu et al.) and
# without its nonlinear layers (no decoder epochs: the linear model it starts from),
# each pretrained on the 30 objects and fine-tuned on the dragon, exported within the
# shared budgets (4 MiB / 1 MiB), evaluated under env/test. Runs after
# scripts/reference.sh (its bakes, environment sets and models in target/reference/n128);
# writes docs/research/n128/neural_ablation/. The commands are reference.sh's under
# NBF_REFERENCE_ALL=1, without the 8-object rows.
set -euo pipefail
cd "$(dirname "$0")/../../.."
A=${NBF_ASSETS:-../shared/assets}
R=target/reference/n128 OUT=docs/research/n128/neural_ablation
NBF=target/release/nbf
cargo build --release -q -p nbf-trainer
EXTRA=$(cd "$A/meshes/extra" && ls *.off.gz | sed 's/\.off\.gz$//' | while read -r m; do printf '%s ' "$R/x_$m.bake"; done)
TRAIN="$R/bunny.bake $R/bull.bake $R/camel.bake $R/lion.bake $R/homer.bake $R/bear.bake $R/diplodocus.bake $R/man.bake"
SAMPLE="--max-training-images 65536"
step() {
  local name=$1 output=$2
  shift 2
  if [ -e "$output" ]; then echo "$name: kept $output"; return; fi
  local start=$SECONDS
  "$@"
  echo "$name: $((SECONDS - start)) s" | tee -a "$R/times_ablation.txt"
}
step "train neural_shared_30" "$R/neural_shared_30/model.ckpt" $NBF train --config trainer/configs/neural.toml --mode shared $SAMPLE \
  --transfer $TRAIN $EXTRA --envs $R/train_real.envs --out $R/neural_shared_30
step "train neural_linear_30" "$R/neural_linear_30/model.ckpt" $NBF train --config trainer/configs/neural.toml --dpi-epochs 0 $SAMPLE \
  --transfer $TRAIN $EXTRA --envs $R/train_real.envs --out $R/neural_linear_30
ex() { step "export $2" "$R/dragon_$2.nbf" $NBF export --model "$R/$1/model.ckpt" --scene $R/dragon.bake "${@:3}" --out "$R/dragon_$2.nbf"; }
ex neural_shared_30 neural_shared_30 --pretrained
ex neural_shared_30 neural_shared_fine_tuned --fine-tune
ex neural_linear_30 neural_linear_30 --pretrained
ex neural_linear_30 neural_linear_fine_tuned --fine-tune --decoder-steps 0
step "eval" "$OUT/results.md" $NBF eval --scene $R/dragon.bake --maps "$A/env/test" --sh-orders --pca-k --pca-int8-k \
  --blob "nbf neural, pretrained, 30 objects=$R/dragon_neural_30.nbf" \
  "nbf neural, shared, pretrained, 30 objects=$R/dragon_neural_shared_30.nbf" \
  "nbf neural without its nonlinear layers, pretrained, 30 objects=$R/dragon_neural_linear_30.nbf" \
  "nbf neural, fine-tuned on the dragon=$R/dragon_neural_fine_tuned.nbf" \
  "nbf neural, shared, fine-tuned on the dragon=$R/dragon_neural_shared_fine_tuned.nbf" \
  "nbf neural without its nonlinear layers, fine-tuned=$R/dragon_neural_linear_fine_tuned.nbf" \
  --frame object --width 384 --height 384 --sheet-only --out "$OUT"
find "$OUT" -name sheet.png -delete
find "$OUT" -type d -empty -delete
