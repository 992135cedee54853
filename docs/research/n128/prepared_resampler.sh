#!/usr/bin/env bash
# Issue 35, item 2: what the prepared resampler (`resample::PreparedMap`, a map turned
# every frame) costs against the exact one, on the training object elk (meshes/extra)
# baked at 128 with its floor, under four training maps (object view) and ten skies
# of `nbf sky` that the time-of-day sweep does not use (shadow view): the row "the
# truth, maps by the prepared resampler" of `nbf eval --prepared-truth`, the bake
# integrated exactly under each map as that resampler gives it, scored against the
# same under the exact resampler. Tables into docs/research/n128/prepared/.
set -euo pipefail
cd "$(dirname "$0")/../../.."
A=${NBF_ASSETS:-../shared/assets} OUT=docs/research/n128/prepared T=target/prepared
NBF=target/release/nbf
cargo build --release -q -p nbf-trainer
mkdir -p $T $OUT
[ -f $T/elk.bake ] || $NBF bake --mesh $A/meshes/extra/elk.off.gz --floor --res 128 --rays-per-texel 1 --out $T/elk.bake
[ -d $T/skies ] || $NBF sky --elevations 3,8,15,30,55 --azimuths 45,225 --out $T/skies
MAPS=$(for m in sunset venice warehouse workshop; do printf '%s ' "$A/env/train/pmndrs_$m.exr"; done)
for set in maps skies; do
  if [ $set = maps ]; then M=$MAPS F=object; else M=$T/skies F=shadow; fi
  $NBF eval --scene $T/elk.bake --maps $M --sh-orders --pca-k --pca-int8-k --prepared-truth \
    --frame $F --width 256 --height 256 --sheet-only --out $T/$set >/dev/null
  cp $T/$set/results.md $OUT/elk_$set.md
done
