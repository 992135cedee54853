# Issue 34, criterion 1: the 30 training objects (the reference's 8 and the 22 of
# meshes/extra), each on its floor, baked at N = 128 with one ray per texel: the
# visibility bits of data files version 3. Prints each bake's time and the total;
# /usr/bin/time gives the peak memory of each.
set -e
cd "$(dirname "$0")/../../.."; D=target/research/n128; NBF=${NBF:-target/release/nbf}
A=${NBF_ASSETS:-../shared/assets}
mkdir -p $D/train
start=$SECONDS
for m in $A/meshes/bunny.obj.gz $A/meshes/{bull,camel,lion,homer,bear,diplodocus,man}.off.gz $A/meshes/extra/*.off.gz; do
  name=$(basename $m); name=${name%%.*}
  /usr/bin/time -f "$name: %e s, %M KB peak" $NBF bake --mesh $m --floor --res 128 --rays-per-texel 1 --out $D/train/$name.bake 2>&1 | grep -E "baked|peak"
done
echo "30 objects: $((SECONDS - start)) s"
du -ch $D/train/*.bake | tail -1
