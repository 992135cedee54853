#!/usr/bin/env bash
# Issue 50, item 3: nbf's neural recipe in shared mode (Xu et al.: one basis for
# transfer images and environment maps, trainer/src/fit/neural, `fit_shared`) against
# separate mode at N = 128, both trained the same way on the reference's 8 training
# objects under the 16 training maps (64 rotations), pretrained only, exported for the
# unseen dragon within 4 MiB and evaluated under env/test beside PCA-64 int8 fitted on
# the same objects. Each training prints its held-out relative reconstruction error of
# the transfer images (the one measure both modes share); time and peak memory of
# every step go to $R/times.txt. Bakes of one ray per texel, the dragon's too (a
# comparison of two models, not the reference's truth): set R to reuse a run's.
# Writes docs/research/n128/shared_mode/.
set -euo pipefail
cd "$(dirname "$0")/../../.."
A=${NBF_ASSETS:-../shared/assets}
R=${R:-target/research/n128/shared_mode} OUT=docs/research/n128/shared_mode
NBF=${NBF:-target/release/nbf}
[ -x "$NBF" ] || cargo build --release -q -p nbf-trainer
mkdir -p "$R" "$OUT"
step() {
  local name=$1 output=$2
  shift 2
  if [ -e "$output" ]; then echo "$name: kept $output"; return; fi
  /usr/bin/time -f "$name: %e s, peak %M KB" -a -o "$R/times.txt" "$@"
  tail -1 "$R/times.txt"
}
for m in bunny.obj bull.off camel.off lion.off homer.off bear.off diplodocus.off man.off; do
  step "bake ${m%.*}" "$R/${m%.*}.bake" $NBF bake --mesh "$A/meshes/$m.gz" --floor --res 128 --rays-per-texel 1 --out "$R/${m%.*}.bake"
done
step "bake dragon" "$R/dragon.bake" $NBF bake --mesh "$A/meshes/dragon_vrip_res2.ply.gz" --floor --res 128 --rays-per-texel 1 --out "$R/dragon.bake"
step "envs" "$R/train.envs" $NBF envs --in "$A/env/train" --res 128 --rotations 64 --seed 1 --out "$R/train.envs"
TRAIN=$(for m in bunny bull camel lion homer bear diplodocus man; do printf '%s ' "$R/$m.bake"; done)
for mode in separate shared; do
  step "train $mode" "$R/$mode/model.ckpt" bash -c "$NBF train --config trainer/configs/neural.toml --mode $mode \
    --max-training-images 65536 --transfer $TRAIN --envs $R/train.envs --out $R/$mode 2> >(grep -v '^ ' > $R/$mode.log)"
  grep -h "reconstruction" "$R/$mode.log"
  step "export $mode" "$R/dragon_$mode.nbf" $NBF export --model "$R/$mode/model.ckpt" --scene "$R/dragon.bake" --pretrained --out "$R/dragon_$mode.nbf"
done
BLOBS=("nbf neural, separate, pretrained, 8 objects=$R/dragon_separate.nbf" "nbf neural, shared, pretrained, 8 objects=$R/dragon_shared.nbf")
# NBF_OLD: a binary of the shared mode before its fix (42d6b9c: equal weights, light
# metric, centred), trained and exported the same way, for its row.
if [ -n "${NBF_OLD:-}" ]; then
  step "train shared (before the fix)" "$R/shared_old/model.ckpt" bash -c "$NBF_OLD train --config trainer/configs/neural.toml --mode shared \
    --max-training-images 65536 --transfer $TRAIN --envs $R/train.envs --out $R/shared_old 2> >(grep -v '^ ' > $R/shared_old.log)"
  step "export shared (before the fix)" "$R/dragon_shared_old.nbf" $NBF_OLD export --model "$R/shared_old/model.ckpt" --scene "$R/dragon.bake" --pretrained --out "$R/dragon_shared_old.nbf"
  BLOBS+=("nbf neural, shared before the fix (42d6b9c), pretrained, 8 objects=$R/dragon_shared_old.nbf")
fi
step "eval" "$OUT/results.md" $NBF eval --scene "$R/dragon.bake" --maps "$A/env/test" --sh-orders --pca-k --pca-int8-k 64 --wavelet-bytes \
  --pca-train $TRAIN --fits "$R/fits" --blob "${BLOBS[@]}" --frame object --width 384 --height 384 --sheet-only --out "$OUT"
# Both modes fine-tuned on the dragon (`nbf export` without --pretrained), within 1 MiB.
for mode in separate shared; do
  step "fine-tune $mode" "$R/dragon_${mode}_ft.nbf" $NBF export --model "$R/$mode/model.ckpt" --scene "$R/dragon.bake" --out "$R/dragon_${mode}_ft.nbf"
done
step "eval, fine-tuned" "$OUT/fine_tuned/results.md" $NBF eval --scene "$R/dragon.bake" --maps "$A/env/test" --sh-orders --pca-k --pca-int8-k 64 \
  --wavelet-bytes --pca-train $TRAIN --fits "$R/fits" --blob "nbf neural, separate, fine-tuned on the dragon=$R/dragon_separate_ft.nbf" \
  "nbf neural, shared, fine-tuned on the dragon=$R/dragon_shared_ft.nbf" --frame object --width 384 --height 384 --sheet-only --out "$OUT/fine_tuned"
# The seed's claim where it is made, the shadow's contour: the dragon and its floor
# under the 24 skies of the reference's sweep, in the shadow view.
step "skies" "$R/sweep" $NBF sky --elevations 2,5,10,20,40,70 --azimuths 0,90,180,270 --out "$R/sweep"
step "eval, sweep, shadow view" "$OUT/sweep_shadow/results.md" $NBF eval --scene "$R/dragon.bake" --maps "$R/sweep" \
  --sh-orders --pca-k --pca-int8-k 64 --wavelet-bytes --pca-train $TRAIN --fits "$R/fits" --blob "${BLOBS[@]:0:2}" \
  --frame shadow --width 384 --height 384 --out "$OUT/sweep_shadow"
python3 scripts/sweep_summary.py "$OUT/sweep_shadow/results.json" "$OUT/sweep_shadow/elevation.png" >"$OUT/sweep_shadow/elevation.md"
# Kept: the sheets of one low sun (the shadow's edge long on the floor) and one test map.
find "$OUT" -name '*.png' ! -path '*/sky-e10-a90-t3/sheet.png' ! -path '*/blender_city/sheet.png' ! -name elevation.png -delete
find "$OUT" -type d -empty -delete
python3 scripts/halve_sheets.py "$OUT"
for mode in separate shared; do grep -h "reconstruction" "$R/$mode.log" | sed "s/^/$mode: /"; done > "$OUT/reconstruction.txt"
cp "$R/times.txt" "$OUT/times.txt"
