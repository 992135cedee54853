#!/usr/bin/env bash
# Whether a change to the trainer keeps its models bit for bit: trains the four committed
# recipes (trainer/configs/) with two builds of nbf on the same small data, exports each
# model pretrained (and the coded and neural ones fine-tuned), and compares the blobs
# with cmp. Exits 1 if any differ.
#
#   scripts/same-models.sh OLD_NBF OLD_CONFIGS [NEW_NBF] [NEW_CONFIGS]
#
# OLD_NBF is an nbf binary built before the change, OLD_CONFIGS the folder of its
# configs under the kinds' names, coded.toml to networks.toml (for a build before the
# configs took those names: `git show REV:trainer/configs/reference.toml > OLD/coded.toml`,
# `paper.toml` as `networks.toml`); the new ones
# default to target/release/nbf and trainer/configs. The data is the homer bake and the
# training environment set of scripts/reference.sh (target/reference/), 3,000 transfer
# images, one epoch of each trained stage: about 2 minutes a build on this machine.
set -euo pipefail
cd "$(dirname "$0")/.."
old_nbf=$(realpath "$1")
old_configs=$(realpath "$2")
new_nbf=$(realpath "${3:-target/release/nbf}")
new_configs=$(realpath "${4:-trainer/configs}")
R=target/reference
for f in "$R/homer.bake" "$R/train.envs"; do
  [ -f "$f" ] || { echo "scripts/same-models.sh: $f is missing (scripts/reference.sh makes it)" >&2; exit 2; }
done
out=target/same-models
rm -rf "$out"

models() {
  local nbf=$1 configs=$2 dir=$3
  mkdir -p "$dir"
  for recipe in coded linear neural networks; do
    local epochs=()
    case $recipe in
      networks) epochs=(--epochs 1 --dpi-epochs 1) ;;
      linear | neural) epochs=(--dpi-epochs 1) ;;
    esac
    "$nbf" train --config "$configs/$recipe.toml" --transfer "$R/homer.bake" --envs "$R/train.envs" \
      --max-training-images 3000 "${epochs[@]}" --out "$dir/$recipe" >"$dir/$recipe.log" 2>&1
    local model=$dir/$recipe/model.ckpt
    case $recipe in
      coded)
        "$nbf" export --model "$model" --scene "$R/homer.bake" --pretrained --out "$dir/$recipe.nbf" >>"$dir/$recipe.log" 2>&1
        "$nbf" export --model "$model" --scene "$R/homer.bake" --directions 32 --out "$dir/$recipe.tuned.nbf" >>"$dir/$recipe.log" 2>&1 ;;
      neural)
        "$nbf" export --model "$model" --scene "$R/homer.bake" --pretrained --out "$dir/$recipe.nbf" >>"$dir/$recipe.log" 2>&1
        "$nbf" export --model "$model" --scene "$R/homer.bake" --decoder-steps 50 --out "$dir/$recipe.tuned.nbf" >>"$dir/$recipe.log" 2>&1 ;;
      *)
        "$nbf" export --model "$model" --scene "$R/homer.bake" --out "$dir/$recipe.nbf" >>"$dir/$recipe.log" 2>&1 ;;
    esac
    echo "$dir: $recipe trained and exported"
  done
}

models "$old_nbf" "$old_configs" "$out/old"
models "$new_nbf" "$new_configs" "$out/new"
status=0
for blob in "$out"/old/*.nbf; do
  name=$(basename "$blob")
  if cmp -s "$blob" "$out/new/$name"; then echo "same: $name"; else echo "DIFFERENT: $name"; status=1; fi
done
exit $status
