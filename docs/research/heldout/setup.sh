set -e
cd "$(dirname "$0")/../../.."
D=target/research; A=../shared/assets; NBF=target/release/nbf; mkdir -p $D/envtrain $D/envval
for m in bull camel lion homer bear diplodocus man; do [ -f $D/$m.bake ] || $NBF bake --mesh $A/meshes/$m.off.gz --floor --rays-per-texel 2 --out $D/$m.bake; done
[ -f $D/bunny.bake ] || $NBF bake --mesh $A/meshes/bunny.obj.gz --floor --rays-per-texel 2 --out $D/bunny.bake
for f in $A/env/train/*.exr; do case $(basename $f .exr) in pmndrs_sunset|pmndrs_city|pmndrs_studio|pmndrs_forest) ln -sf $(realpath $f) $D/envval/;; *) ln -sf $(realpath $f) $D/envtrain/;; esac; done
$NBF envs --in $D/envval --rotations 8 --seed 7 --sun-fraction 0.5 --out $D/val.envs
$NBF envs --in $D/envval --rotations 8 --seed 7 --out $D/valreal.envs
$NBF envs --in $D/envtrain --rotations 16 --seed 1 --out $D/trainsel_nosun.envs
$NBF envs --in $D/envtrain --rotations 16 --seed 1 --sun-fraction 0.5 --out $D/trainsel.envs
for m in lion diplodocus bunny; do cargo run --release -p nbf-trainer --example dump_coverage -- $D/$m.bake $D/$m.cov 256; done
for m in lion diplodocus; do [ -f $D/${m}64.bake ] || $NBF bake --mesh $A/meshes/$m.off.gz --floor --rays-per-texel 64 --seed 5 --out $D/${m}64.bake; done
echo SETUP DONE
