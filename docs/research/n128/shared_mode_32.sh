#!/usr/bin/env bash
# Issue 50, item 3, where shared mode's fix was chosen: at N = 32 on held-out data
# only. The neural recipe in both modes trained on 7 of the reference's training
# objects (man held out) under 12 of the 16 training maps (64 rotations; dawn, hall,
# night and warehouse held out), pretrained blobs of man evaluated under the 4 held-out
# maps beside PCA-64 int8 fitted on the 7, and both fine-tuned on man. About 6 minutes. Writes target/research/shared32/.
set -euo pipefail
cd "$(dirname "$0")/../../.."
A=${NBF_ASSETS:-../shared/assets}
R=target/research/shared32 NBF=${NBF:-target/release/nbf}
[ -x "$NBF" ] || cargo build --release -q -p nbf-trainer
mkdir -p "$R/train_maps" "$R/held_maps"
for f in "$A"/env/train/*.exr; do
  case $(basename "$f") in
    *dawn*|*hall*|*night*|*warehouse*) ln -sf "$(realpath "$f")" "$R/held_maps/" ;;
    *) ln -sf "$(realpath "$f")" "$R/train_maps/" ;;
  esac
done
for m in bunny.obj bull.off camel.off lion.off homer.off bear.off diplodocus.off man.off; do
  [ -f "$R/${m%.*}.bake" ] || $NBF bake --mesh "$A/meshes/$m.gz" --floor --res 32 --rays-per-texel 2 --out "$R/${m%.*}.bake"
done
[ -f "$R/train.envs" ] || $NBF envs --in "$R/train_maps" --res 32 --rotations 64 --seed 1 --out "$R/train.envs"
TRAIN=$(for m in bunny bull camel lion homer bear diplodocus; do printf '%s ' "$R/$m.bake"; done)
for mode in separate shared; do
  [ -f "$R/$mode/model.ckpt" ] || $NBF train --config trainer/configs/neural.toml --mode $mode --transfer $TRAIN \
    --envs "$R/train.envs" --out "$R/$mode" 2>&1 | grep -E "reconstruction|done in"
  [ -f "$R/man_$mode.nbf" ] || $NBF export --model "$R/$mode/model.ckpt" --scene "$R/man.bake" --pretrained --out "$R/man_$mode.nbf" >/dev/null
  [ -f "$R/man_${mode}_ft.nbf" ] || $NBF export --model "$R/$mode/model.ckpt" --scene "$R/man.bake" --out "$R/man_${mode}_ft.nbf" >/dev/null 2>&1
done
$NBF eval --scene "$R/man.bake" --maps "$R/held_maps" --sh-orders --pca-k --pca-int8-k 64 --wavelet-bytes --pca-train $TRAIN \
  --blob "separate=$R/man_separate.nbf" "shared=$R/man_shared.nbf" \
  "separate, fine-tuned=$R/man_separate_ft.nbf" "shared, fine-tuned=$R/man_shared_ft.nbf" --width 256 --height 256 --sheet-only --out "$R/eval" >/dev/null
sed -n '/## Mean/,/## Worst/p' "$R/eval/results.md"
