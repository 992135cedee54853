#!/usr/bin/env bash
# Issue 35, item 2: how `nbf export` stores the light projection within 4 MiB, chosen
# on training objects (elk and bones of meshes/extra) under maps and skies that no
# choice elsewhere looks at: 4 of the training maps (object view) and 10 skies of
# `nbf sky` at elevations and azimuths the time-of-day sweep does not use (shadow
# view). Rows: the dense f16 projection (27 MB), its tiled Haar support in f16
# (2,511 coefficients per cluster) and in int8 (4,997). Runs after
# scripts/reference.sh (its bakes and its pretrained coded model); tables into
# docs/research/n128/selection/.
set -euo pipefail
cd "$(dirname "$0")/../../.."
A=${NBF_ASSETS:-../shared/assets} R=target/reference/n128 OUT=docs/research/n128/selection T=target/selection
NBF=target/release/nbf
cargo build --release -q -p nbf-trainer
mkdir -p $T $OUT
$NBF sky --elevations 3,8,15,30,55 --azimuths 45,225 --out $T/skies
MAPS=$(for m in sunset venice warehouse workshop; do printf '%s ' "$A/env/train/pmndrs_$m.exr"; done)
for o in elk bones; do
  $NBF export --model $R/nbf_30/model.ckpt --scene $R/x_$o.bake --pretrained --no-shared-budget --out $T/${o}_dense.nbf
  $NBF export --model $R/nbf_30/model.ckpt --scene $R/x_$o.bake --pretrained --out $T/${o}_f16.nbf
  $NBF export --model $R/nbf_30/model.ckpt --scene $R/x_$o.bake --pretrained --weights i8 --out $T/${o}_i8.nbf
  B=("dense f16 projection=$T/${o}_dense.nbf" "tiled Haar support, f16=$T/${o}_f16.nbf" "tiled Haar support, int8=$T/${o}_i8.nbf")
  for set in maps skies; do
    if [ $set = maps ]; then M=$MAPS F=object; else M=$T/skies F=shadow; fi
    $NBF eval --scene $R/x_$o.bake --maps $M --sh-orders --pca-k --pca-int8-k --blob "${B[@]}" \
      --frame $F --width 256 --height 256 --sheet-only --out $T/${o}_$set >/dev/null
    cp $T/${o}_$set/results.md $OUT/${o}_$set.md
  done
done
