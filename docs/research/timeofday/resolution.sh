# Issue 23, criterion 4: how far is the truth at N = 32 from the truth at N = 64 and
# N = 128 under the reference's time-of-day sweep (6 elevations x 4 azimuths)? The
# demo's dragon (trainer/demo, 5,205 vertices) and its floor, every bake with the
# reference's 64 rays per texel at N = 32 and 64 (two seeds at 64: the noise), 16 at
# N = 128 (the same rays per vertex as N = 64). Scored as `nbf eval` scores methods:
# 8-bit RMSE of the pictures against the N = 128 bake, which frames the dragon and
# its shadow. No method is fitted or chosen here.
set -e
cd "$(dirname "$0")/../../.."; D=target/research/resolution; NBF=target/release/nbf
MESH=trainer/demo/dragon_vrip_res4.ply.gz
mkdir -p $D
[ -d $D/sweep ] || $NBF sky --elevations 2,5,10,20,40,70 --azimuths 0,90,180,270 --out $D/sweep
bake() { [ -f $D/$1.bake ] || /usr/bin/time -f "$1: %e s" $NBF bake --mesh $MESH --floor --res $2 --rays-per-texel $3 --seed $4 --out $D/$1.bake; }
bake n32 32 64 0
bake n64 64 64 0
bake n64_seed1 64 64 1
bake n128 128 16 0
for view in scene shadow; do
  $NBF eval --scene $D/n128.bake --maps $D/sweep --sh-orders --pca-k --pca-int8-k --frame $view \
    --width 256 --height 256 --sheet-only --bake n32=$D/n32.bake n64=$D/n64.bake n64_seed1=$D/n64_seed1.bake \
    --out $D/eval_$view > /dev/null
done
python3 - $D <<'PY'
import json, sys
for view in ("scene", "shadow"):
    rows = json.load(open(f"{sys.argv[1]}/eval_{view}/results.json"))
    by = {}
    for r in rows:
        e = int(r["env"].split("-")[1][1:])
        by.setdefault(r["method"], {}).setdefault(e, []).append(r["rmse"])
    els = sorted(next(iter(by.values())))
    print(f"\nview {view}: mean 8-bit RMSE against N = 128, by sun elevation (degrees)\n")
    print("| bake | " + " | ".join(map(str, els)) + " | mean | worst |")
    print("|---" * (len(els) + 3) + "|")
    for m, v in by.items():
        allv = [x for e in els for x in v[e]]
        print(f"| {m} | " + " | ".join(f"{sum(v[e])/len(v[e]):.2f}" for e in els) + f" | {sum(allv)/len(allv):.2f} | {max(allv):.2f} |")
PY
