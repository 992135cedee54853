# Issue 35, criterion 1: the PCA and CPCA baselines of the reference at N = 128 held
# to the shared budgets (`nbf eval --within-budget`: 4 MiB fitted on the 30 training
# bakes, 1 MiB on the dragon), beside the rows without them and nbf's blobs, under
# env/test (object view) and the time-of-day sweep (shadow view). Runs on the output
# of `bash scripts/reference.sh` and takes its kept fits (target/reference/n128/fits):
# only the budgeted ones are fitted. Tables into docs/results/n128/budget/.
set -e
cd "$(dirname "$0")/../../.."; R=target/reference/n128; NBF=${NBF:-target/release/nbf}
A=${NBF_ASSETS:-../shared/assets}; OUT=docs/results/n128/budget
TRAIN=$(for m in bunny bull camel lion homer bear diplodocus man; do printf '%s ' $R/$m.bake; done)
EXTRA=$(cd $A/meshes/extra && ls *.off.gz | sed "s|\.off\.gz$|.bake|; s|^|$R/x_|" | tr '\n' ' ')
BLOBS=("nbf neural, pretrained, 30 objects=$R/dragon_neural_30.nbf" "nbf, pretrained, 30 objects=$R/dragon_nbf_30.nbf"
  "nbf neural, fine-tuned on the dragon=$R/dragon_neural_fine_tuned.nbf" "nbf, fine-tuned on the dragon=$R/dragon_nbf_fine_tuned.nbf")
for maps in test sweep; do
  if [ $maps = test ]; then M=$A/env/test F=object O=$R/budget; else M=$R/sweep F=shadow O=$R/budget_sweep_shadow; fi
  /usr/bin/time -f "eval $maps, $F view: %e s, %M KB peak" $NBF eval --scene $R/dragon.bake --maps $M \
    --sh-orders --pca-k --pca-int8-k 64 --cpca 16x63 --pca-train $TRAIN $EXTRA --scene-pca-int8-k 64 \
    --scene-cpca 8x63 --fits $R/fits --within-budget --blob "${BLOBS[@]}" \
    --frame $F --width 384 --height 384 --sheet-only --out $O
done
mkdir -p $OUT/sweep_shadow
cp $R/budget/results.{md,json} $OUT/
cp $R/budget_sweep_shadow/results.{md,json} $OUT/sweep_shadow/
python3 scripts/sweep_summary.py $R/budget_sweep_shadow/results.json $R/budget_elevation.png >$OUT/sweep_shadow/elevation.md
