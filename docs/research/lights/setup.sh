# Held-out lights of issue 49, and the objects they are tried on, at side N (default 32).
# From the repository root, on a release build (`cargo build --release -p nbf-trainer
# --examples`): bash docs/research/lights/setup.sh [N]. Writes into target/lights/.
#
# - maps/: the 4 training maps the research protocol holds out (docs/research/README.md);
# - skies/: 19 clear skies of `nbf sky`: low suns (2 and 5 degrees, two azimuths, turbidity
#   2 and 6), suns at 15, 35 and 60 degrees at turbidity 2, 4 and 8, and two hazy ones
#   (turbidity 10 at 10 and 30 degrees);
# - made/: 3 rooms lit by small lamps and a window and 3 nights of a moon and far street
#   lights (`trainer/examples/made_lights.rs`): kinds the training maps lack;
# - envtrain/ and train12.envs: the other 12 training maps, 16 rotations each, what a
#   model chosen on these lights trains on;
# - train<N>/: the six training objects (2 rays per texel); lion<N>.bake and
#   diplodocus<N>.bake: the held-out objects (16 rays per texel at 32, 4 at 128).
set -e
cd "$(dirname "$0")/../../.."
N=${1:-32}; D=target/lights; A=../shared/assets; NBF=target/release/nbf
mkdir -p $D/maps $D/skies $D/envtrain $D/train$N
for f in $A/env/train/*.exr; do
  case $(basename $f .exr) in
    pmndrs_sunset|pmndrs_city|pmndrs_studio|pmndrs_forest) ln -sf $(realpath $f) $D/maps/;;
    *) ln -sf $(realpath $f) $D/envtrain/;;
  esac
done
$NBF sky --elevations 2,5 --azimuths 45,200 --turbidity 2,6 --out $D/skies
$NBF sky --elevations 15,35,60 --azimuths 100 --turbidity 2,4,8 --out $D/skies
$NBF sky --elevations 10,30 --azimuths 300 --turbidity 10 --out $D/skies
target/release/examples/made_lights $D/made 3 1024
[ -f $D/train$N.envs ] || $NBF envs --in $D/envtrain --rotations 16 --seed 1 --res $N --out $D/train$N.envs
for m in bunny:obj bull:off camel:off homer:off bear:off man:off; do
  n=${m%%:*}
  [ -f $D/train$N/$n.bake ] || $NBF bake --mesh $A/meshes/$n.${m##*:}.gz --floor --res $N --rays-per-texel 2 --out $D/train$N/$n.bake
done
RAYS=$([ "$N" -le 32 ] && echo 16 || echo 4)
for m in lion diplodocus; do
  [ -f $D/$m$N.bake ] || $NBF bake --mesh $A/meshes/$m.off.gz --floor --res $N --rays-per-texel $RAYS --out $D/$m$N.bake
done
echo "lights and objects in $D"
