# Issue 34, criterion 1: the test scene's truth at N = 128 (the reference dragon,
# dragon_vrip_res2, and its floor) by the adaptive bake, one ray per texel and 32 more
# in each texel on a shadow edge or the horizon, with two seeds; the two scored
# against each other under env/test and the 24 skies of the time-of-day sweep, in the
# object view and the shadow view (`nbf eval --bake`, exact integration of both).
set -e
cd "$(dirname "$0")/../../.."; D=target/research/n128; NBF=${NBF:-target/release/nbf}
A=${NBF_ASSETS:-../shared/assets}
mkdir -p $D
for seed in 0 1; do
  [ -f $D/dragon_s$seed.bake ] || /usr/bin/time -f "bake seed $seed: %e s, %M KB peak" $NBF bake \
    --mesh $A/meshes/dragon_vrip_res2.ply.gz --floor --res 128 --rays-per-texel 1 --edge-rays 32 --seed $seed --out $D/dragon_s$seed.bake
done
[ -d $D/sweep ] || $NBF sky --elevations 2,5,10,20,40,70 --azimuths 0,90,180,270 --out $D/sweep
for maps in test sweep; do
  if [ $maps = test ]; then M=$A/env/test; else M=$D/sweep; fi
  for frame in object shadow; do
    /usr/bin/time -f "eval $maps, $frame view: %e s, %M KB peak" $NBF eval --scene $D/dragon_s0.bake --maps $M \
      --sh-orders 8 --pca-k --pca-int8-k --bake "seed 1=$D/dragon_s1.bake" \
      --frame $frame --width 384 --height 384 --sheet-only --out $D/conv_${maps}_$frame
    grep -A3 "^## Mean" $D/conv_${maps}_$frame/results.md | tail -1
  done
done
