# The ablation on held-out training objects (lion, diplodocus) and maps (envval):
# from the paper's networks as published to the neural recipe, one fix per row.
set -e
cd "$(dirname "$0")/../../.."; D=target/research; NBF=target/release/nbf
[ -f $D/trainsel_sun64.envs ] || $NBF envs --in $D/envtrain --res 32 --rotations 64 --seed 1 --sun-fraction 0.5 --out $D/trainsel_sun64.envs
cfg() { sed "s#target/reference/train_real.envs#target/research/trainsel_real.envs#; s#target/reference/train.envs#target/research/trainsel_sun64.envs#; s#target/reference/#target/research/#" trainer/configs/$1.toml | grep -v 'lion.bake\|diplodocus.bake'; }
cfg paper > $D/abl_paper.toml
cfg paper | sed 's/^light_input = "log1p"/light_input = "linear"/; s/^dot_product = false/dot_product = true/' > $D/abl_paper_dot.toml
cfg linear > $D/abl_linear.toml
for r in paper paper_dot linear; do
  [ -f $D/abl_$r/model.ckpt ] || (time $NBF train --config $D/abl_$r.toml --out $D/abl_$r) > $D/abl_$r.train.log 2>&1
  for m in lion diplodocus; do $NBF export --model $D/abl_$r/model.ckpt --scene $D/${m}64.bake --out $D/${m}_abl_$r.nbf > /dev/null 2>&1; done
done
[ -f $D/val28_neural_linear/model.ckpt ] || $NBF train --config $D/val28_neural.toml --dpi-epochs 0 --out $D/val28_neural_linear > /dev/null 2>&1
for m in lion diplodocus; do
  $NBF export --model $D/val28_neural_linear/model.ckpt --scene $D/${m}64.bake --pretrained --out $D/${m}_n28lin_pre.nbf > /dev/null 2>&1
  $NBF eval --scene $D/${m}64.bake --maps $D/envval --sh-orders --pca-k --pca-int8-k 64 --pca-train $D/bunny.bake $D/bull.bake $D/camel.bake $D/homer.bake $D/bear.bake $D/man.bake \
    --width 256 --height 256 --sheet-only \
    --blob "1 paper=$D/${m}_abl_paper.nbf" "2 linear light and dot head=$D/${m}_abl_paper_dot.nbf" "3 principal=$D/${m}_abl_linear.nbf" \
    "4 light-weighted int8=$D/${m}_neural_linear_pre.nbf" "5 nonlinear decoder=$D/${m}_neural_pre.nbf" \
    "6a 28 objects, linear=$D/${m}_n28lin_pre.nbf" "6 28 objects=$D/${m}_n28_pre.nbf" \
    "7a fine-tuned, linear=$D/${m}_neural_linear_ft.nbf" "7 fine-tuned=$D/${m}_v_s4000_ft.nbf" \
    "coded pretrained 6=$D/${m}_coded_pre.nbf" "coded pretrained 28=$D/${m}_c28_pre.nbf" "coded fine-tuned=$D/${m}_coded_ft.nbf" \
    --out $D/eval_ablation_$m > /dev/null 2>&1
done
for m in lion diplodocus; do grep -A20 '^## Mean' $D/eval_ablation_$m/results.md | grep '^| ' | cut -d'|' -f2,6,9; done
