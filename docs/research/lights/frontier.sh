# The frontier of README.md at side N (default 32), after setup.sh N: trains the coded
# and neural recipes on the six train<N>/ bakes and train<N>.envs, exports each for
# lion and diplodocus pretrained and fine-tuned (at N = 128 also with the dense light
# side, --no-shared-budget), and evaluates every baseline at 16 to 256 bytes per
# vertex beside them under the 29 held-out lights. Writes into target/lights/.
set -e
cd "$(dirname "$0")/../../.."
N=${1:-32}; D=target/lights; NBF=target/release/nbf
T="/usr/bin/time -f %es_%MKB"
transfer=$(for m in bunny bull camel homer bear man; do printf '"%s/train%s/%s.bake",' $D $N $m; done)
for kind in coded neural; do
  { printf 'seed = 1\ntransfer = [%s]\nenvs = ["%s/train%s.envs"]\nval_fraction = 0.05\n\n' "$transfer" $D $N
    sed -n '/^\[recipe\]/,$p' trainer/configs/$kind.toml; } > $D/$kind$N.toml
  [ -f $D/$kind$N/model.ckpt ] || $T $NBF train --config $D/$kind$N.toml --out $D/$kind$N
done
for m in lion diplodocus; do
  blobs=()
  for kind in coded neural; do
    $NBF export --model $D/$kind$N/model.ckpt --scene $D/$m$N.bake --pretrained --out $D/${m}${N}_${kind}_pre.nbf
    $T $NBF export --model $D/$kind$N/model.ckpt --scene $D/$m$N.bake --out $D/${m}${N}_${kind}_ft.nbf
    blobs+=("nbf $kind, pretrained=$D/${m}${N}_${kind}_pre.nbf" "nbf $kind, fine-tuned=$D/${m}${N}_${kind}_ft.nbf")
    if [ "$N" -ge 128 ]; then
      $NBF export --model $D/$kind$N/model.ckpt --scene $D/$m$N.bake --pretrained --no-shared-budget --out $D/${m}${N}_${kind}_pre_dense.nbf
      $NBF export --model $D/$kind$N/model.ckpt --scene $D/$m$N.bake --no-shared-budget --out $D/${m}${N}_${kind}_ft_dense.nbf
      blobs+=("nbf $kind, pretrained, dense light=$D/${m}${N}_${kind}_pre_dense.nbf" "nbf $kind, fine-tuned, dense light=$D/${m}${N}_${kind}_ft_dense.nbf")
    fi
  done
  $T $NBF eval --scene $D/$m$N.bake --maps $D/maps $D/skies $D/made \
    --sh-orders 2,3,4,6,8 --pca-k --pca-int8-k 16,32,64,128,256 \
    --cpca 16x15,16x31,16x63,16x127,16x255 --within-budget --pca-train $D/train$N/*.bake \
    --wavelet-bytes 16,32,64,128,256 --fits $D/fits-$m$N --blob "${blobs[@]}" \
    --sheet-only --out $D/frontier-$m$N
  python3 docs/research/lights/frontier.py --png $D/frontier-$m$N.png \
    --title "$m (held out), N = $N, under held-out lights" $D/frontier-$m$N/results.json
done
