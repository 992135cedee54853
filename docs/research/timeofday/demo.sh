# Issue 23, criterion 5: which configuration of `nbf demo` (trainer/src/cli/demo.rs)
# shades a low sun best? Chosen on held-out maps only: skies of `nbf sky` that are
# neither the demo's strip (3, 10, 25, 60 degrees at azimuth 120) nor the reference
# sweep, and maps of env/train with a sun that the demo does not train on. The
# demo's own test map (blender_sunset) is never looked at here.
# usage: demo.sh NAME [RIDGE] [SUN_FRACTION] [SKIES] [DIRECTIONS] [CLUSTERS]
# SKIES: 0, none; R, the 16 training skies' .hdr files through `nbf envs` with R
# rotations (tilted up to 5 degrees); dA, the same 16 skies at A azimuths each,
# evaluated straight into the set (`nbf sky --out X.envs`), as `nbf demo` does.
# The model is fitted on the dragon's own bake, as the demo's is, and exported as
# it is (--pretrained: no refit with export's own clusters and directions).
set -e
cd "$(dirname "$0")/../../.."; D=target/research/demo; NBF=target/release/nbf; A=../shared/assets
name=$1; ridge=${2:-3.0}; sun=${3:-0.0}; skyrot=${4:-0}; dirs=${5:-160}; clusters=${6:-2}
mkdir -p $D/train $D/val
[ -f $D/dragon.bake ] || $NBF bake --mesh trainer/demo/dragon_vrip_res4.ply.gz --floor --rays-per-texel 2 --out $D/dragon.bake
for m in apartment sky studio city; do ln -sf "$(realpath trainer/demo/pmndrs_$m.exr)" $D/train/; done
for m in dawn sunset esplanade bridge venice forest; do ln -sf "$(realpath $A/env/train/pmndrs_$m.exr)" $D/val/; done
[ -d $D/val_skies ] || $NBF sky --elevations 1.5,4,7,12,18,30,45 --azimuths 30,150,270 --out $D/val_skies
[ -d $D/train_skies ] || $NBF sky --elevations 1,2.5,5,8,13,20,35,60 --azimuths 0 --turbidity 2.5,4 --out $D/train_skies
envs="\"$D/train_$sun.envs\""
[ -f $D/train_$sun.envs ] || $NBF envs --in $D/train --rotations 32 --max-tilt 5 --seed 1 --sun-fraction $sun --out $D/train_$sun.envs
if [ "${skyrot#d}" != "$skyrot" ]; then
  a=${skyrot#d}; az=$(python3 -c "print(','.join(str(round((k + 0.5) * 360 / $a, 2)) for k in range($a)))")
  [ -f $D/skies_$skyrot.envs ] || $NBF sky --elevations 1,2.5,5,8,13,20,35,60 --azimuths $az --turbidity 2.5,4 --out $D/skies_$skyrot.envs
  envs="$envs, \"$D/skies_$skyrot.envs\""
elif [ "$skyrot" -gt 0 ]; then
  [ -f $D/skies_$skyrot.envs ] || $NBF envs --in $D/train_skies --rotations $skyrot --seed 2 --out $D/skies_$skyrot.envs
  envs="$envs, \"$D/skies_$skyrot.envs\""
fi
cat > $D/$name.toml <<TOML
seed = 1
transfer = ["$D/dragon.bake"]
envs = [$envs]
[recipe]
kind = "coded"
directions = $dirs
light_ridge = $ridge
bits_per_vertex = 256
clusters = $clusters
TOML
$NBF train --config $D/$name.toml --out $D/$name > $D/$name.train.log 2>&1
$NBF export --model $D/$name/model.ckpt --scene $D/dragon.bake --pretrained --out $D/$name.nbf > $D/$name.export.log 2>&1
$NBF eval --scene $D/dragon.bake --maps $D/val_skies $D/val --sh-orders --pca-k --pca-int8-k 32 \
  --width 256 --height 256 --sheet-only --blob "nbf=$D/$name.nbf" --out $D/eval_$name 2>&1 | grep "worst map" || true
python3 - $D/eval_$name/results.json <<'PY'
import json, sys
rows = json.load(open(sys.argv[1]))
by = {}
for r in rows: by.setdefault(r["env"], {})[r["method"]] = r["rmse"]
pca = [m for m in next(iter(by.values())) if m.startswith("PCA")][0]
sky = [e for e in by if e.startswith("sky")]; real = [e for e in by if not e.startswith("sky")]
for label, es in (("skies", sky), ("real", real)):
    n = sum(by[e]["nbf"] for e in es) / len(es); p = sum(by[e][pca] for e in es) / len(es)
    w = max(es, key=lambda e: by[e]["nbf"] / by[e][pca])
    print(f"{label}: nbf {n:.3f}  {pca} {p:.3f}  worst {by[w]['nbf']/by[w][pca]:.3f} ({w}), loses on {sum(by[e]['nbf'] > by[e][pca] for e in es)} of {len(es)}")
PY
