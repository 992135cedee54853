# Issue 34, criterion 4: nbf's coded recipe (trainer/configs/coded.toml) trained at
# N = 128 on the 30 training objects of bake_training.sh, under the 16 training maps
# with 64 rotations each; its time and peak memory (/usr/bin/time -v). The light
# metric is low-rank and the basis streamed (trainer/README.md, "Linear algebra").
set -e
cd "$(dirname "$0")/../../.."; D=target/research/n128; NBF=${NBF:-target/release/nbf}
A=${NBF_ASSETS:-../shared/assets}
[ -f $D/train_real.envs ] || /usr/bin/time -f "envs: %e s, %M KB peak" $NBF envs --in $A/env/train \
  --res 128 --rotations 64 --seed 1 --out $D/train_real.envs
/usr/bin/time -f "train: %e s, %M KB peak" $NBF train --config trainer/configs/coded.toml \
  --transfer $D/train/*.bake --envs $D/train_real.envs --out $D/runs/coded30 2>&1 | grep -v "^ "
