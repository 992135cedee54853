# usage: variant.sh NAME "sed expression on the neural config"
set -e
cd "$(dirname "$0")/../../.."; D=target/research; NBF=target/release/nbf; name=$1
sed "$2" $D/val_neural.toml > $D/v_$name.toml
$NBF train --config $D/v_$name.toml --out $D/v_$name > $D/v_$name.train.log 2>&1
for m in lion diplodocus; do
  $NBF export --model $D/v_$name/model.ckpt --scene $D/${m}64.bake --pretrained --out $D/${m}_v_${name}_pre.nbf > /dev/null 2>&1
  $NBF export --model $D/v_$name/model.ckpt --scene $D/${m}64.bake --out $D/${m}_v_${name}_ft.nbf > /dev/null 2>&1
  $NBF eval --scene $D/${m}64.bake --maps $D/envval --sh-orders --pca-k --width 256 --height 256 --sheet-only \
    --blob "pre=$D/${m}_v_${name}_pre.nbf" "ft=$D/${m}_v_${name}_ft.nbf" --out $D/eval_v_${name}_$m > /dev/null 2>&1
  grep -A7 '^## Mean' $D/eval_v_${name}_$m/results.md | grep '^| pre\|^| ft' | cut -d'|' -f2,6 | sed "s/^/$name $m /"
done
