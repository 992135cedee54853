# The 22 extra meshes baked for the research protocol; coded and neural recipes trained on
# the 6 training objects + the 22, tested on lion and diplodocus (held out).
set -e
cd "$(dirname "$0")/../../.."; D=target/research; A=../shared/assets; NBF=target/release/nbf
for f in $A/meshes/extra/*.off.gz; do m=$(basename $f .off.gz); [ -f $D/x_$m.bake ] || $NBF bake --mesh $f --floor --rays-per-texel 2 --out $D/x_$m.bake > $D/x_$m.bake.log 2>&1 || echo "bake $m failed"; done
EXTRA=$(ls $D/x_*.bake | sed 's#^#  "#; s#$#",#')
for r in neural coded; do
  awk -v extra="$EXTRA" '{print} /^transfer = \[/{print extra}' $D/val_$r.toml > $D/val28_$r.toml
  $NBF train --config $D/val28_$r.toml --out $D/val28_$r > $D/val28_$r.train.log 2>&1
done
for m in lion diplodocus; do
  $NBF export --model $D/val28_neural/model.ckpt --scene $D/${m}64.bake --pretrained --out $D/${m}_n28_pre.nbf > /dev/null 2>&1
  $NBF export --model $D/val28_coded/model.ckpt --scene $D/${m}64.bake --pretrained --out $D/${m}_c28_pre.nbf > /dev/null 2>&1
  $NBF eval --scene $D/${m}64.bake --maps $D/envval --sh-orders --pca-k --width 256 --height 256 --sheet-only \
    --blob "neural28=$D/${m}_n28_pre.nbf" "coded28=$D/${m}_c28_pre.nbf" "neural6=$D/${m}_neural_pre.nbf" "coded6=$D/${m}_coded_pre.nbf" --out $D/eval_28_$m > /dev/null 2>&1
  grep -A9 '^## Mean' $D/eval_28_$m/results.md | grep '^| neural\|^| coded' | cut -d'|' -f2,6 | tr '\n' ' ' | sed "s/^/$m /"; echo
done
