# Issue 23: does mixing skies with a sun into the coded recipe's light metric stop
# its losses under a low sun? Held-out selection only: the six training objects of
# docs/research/heldout (lion and diplodocus held out), training skies and held-out
# skies from `nbf sky` that are not the reference sweep's, and the four held-out
# real maps of envval/. Run from anywhere after docs/research/heldout/setup.sh.
# usage: run.sh NAME SKY_ROTATIONS [SED]   (SKY_ROTATIONS = 0: the base recipe's maps;
# SED: one more change of the config, e.g. 's/^light_ridge = 3.0/light_ridge = 10.0/')
set -e
cd "$(dirname "$0")/../../.."; D=target/research; NBF=target/release/nbf; name=$1; rot=$2
if [ ! -d $D/skies_train ]; then
  $NBF sky --elevations 1,3,4,7,12,16,25,33,50,62,80 --azimuths 15,75,135,195,255,315 --turbidity 2.5,4 --out $D/skies_train
  $NBF sky --elevations 2.5,6,14,30,55 --azimuths 45,165,285 --out $D/skies_val
fi
if [ "$rot" -gt 0 ]; then
  $NBF envs --in $D/skies_train --res 32 --rotations $rot --seed 2 --out $D/skies_train_$rot.envs
  sed "s#^envs = .*#envs = [\"$D/trainsel_real.envs\", \"$D/skies_train_$rot.envs\"]#" $D/val_coded.toml > $D/tod_$name.toml
else
  cp $D/val_coded.toml $D/tod_$name.toml
fi
if [ -n "${3:-}" ]; then sed -i "$3" $D/tod_$name.toml; fi
$NBF train --config $D/tod_$name.toml --out $D/tod_$name > $D/tod_$name.train.log 2>&1
TRAIN6="$D/bunny.bake $D/bull.bake $D/camel.bake $D/homer.bake $D/bear.bake $D/man.bake"
for m in lion diplodocus; do
  $NBF export --model $D/tod_$name/model.ckpt --scene $D/${m}64.bake --pretrained --out $D/${m}_tod_${name}_pre.nbf > /dev/null 2>&1
  $NBF export --model $D/tod_$name/model.ckpt --scene $D/${m}64.bake --out $D/${m}_tod_${name}_ft.nbf > /dev/null 2>&1
  $NBF eval --scene $D/${m}64.bake --maps $D/skies_val $D/envval --sh-orders --pca-k --pca-int8-k 64 --pca-train $TRAIN6 \
    --scene-pca-int8-k 64 --scene-cpca 8x63 --width 256 --height 256 --sheet-only \
    --blob "pre=$D/${m}_tod_${name}_pre.nbf" "ft=$D/${m}_tod_${name}_ft.nbf" --out $D/eval_tod_${name}_$m > /dev/null 2>&1
done
