#!/usr/bin/env bash
# How time and memory grow with the vertices: bake, export (fine-tuned) and eval of
# the res2 dragon and of the full-resolution dragon (each with its floor), then of
# scene lists of 1, 2 and 4 copies of the res2 dragon side by side on one floor
# (docs/SCENES.md). Wall time and peak resident memory of every step, by GNU time,
# into target/scale/scale.md (the table of docs/results/trainer.md "A level: time and memory").
# The copies stand 0.25 apart (the dragon is 0.2 wide), so they shadow each other;
# the bakes are repeated with them 2.5 apart ("spread"), where a shadow ray meets
# about as many triangles as with one: what the scene's density costs, apart from
# the vertex count.
# Needs ../shared/assets and a finished model (default: the reference run's,
# target/reference/nbf/model.ckpt, from scripts/reference.sh).
#
#   scripts/scale.sh [MODEL]
#
# NBF_SCALE_RAYS: rays per texel of the bakes (4).
set -euo pipefail
cd "$(dirname "$0")/.."
A=${NBF_ASSETS:-../shared/assets}
MODEL=${1:-target/reference/nbf/model.ckpt}
RAYS=${NBF_SCALE_RAYS:-4}
for need in "$A/meshes/dragon_vrip.ply.gz" "$MODEL" /usr/bin/time; do
  [ -e "$need" ] || { echo "scripts/scale.sh: $need is missing" >&2; exit 1; }
done
O=target/scale
mkdir -p "$O"
cargo build --release -p nbf-trainer
NBF=target/release/nbf
MAPS=("$A/env/train/pmndrs_sunset.exr" "$A/env/train/pmndrs_city.exr")
table=$O/scale.md
printf '| scene | vertices | step | wall time (s) | peak memory (MiB) |\n|---|---|---|---|---|\n' >"$table"

# Runs a step under GNU time and adds its row to the table.
measure() {
  local scene=$1 vertices=$2 step=$3
  shift 3
  /usr/bin/time -f '%e %M' -o "$O/time.txt" "$@" >"$O/$scene-$step.log" 2>&1 ||
    { tail -20 "$O/$scene-$step.log"; exit 1; }
  read -r seconds kbytes <"$O/time.txt"
  printf '| %s | %s | %s | %s | %s |\n' "$scene" "$vertices" "$step" "$seconds" "$((kbytes / 1024))" | tee -a "$table"
}

vertices_of() { $NBF inspect --json "$1" | sed -n 's/.*"total_vertices": \([0-9]*\).*/\1/p' | head -1; }

for mesh in dragon_vrip_res2 dragon_vrip; do
  bake=$O/$mesh.bake
  measure "$mesh" "?" bake $NBF bake --mesh "$A/meshes/$mesh.ply.gz" --floor --res 32 --rays-per-texel "$RAYS" --out "$bake"
  v=$(vertices_of "$bake")
  sed -i "s/| $mesh | ? |/| $mesh | $v |/" "$table"
  measure "$mesh" "$v" export $NBF export --model "$MODEL" --scene "$bake" --out "$O/$mesh.nbf"
  measure "$mesh" "$v" eval $NBF eval --scene "$bake" --maps "${MAPS[@]}" --blob "nbf=$O/$mesh.nbf" --out "$O/eval-$mesh"
done

# A scene list of `$1` copies of the res2 dragon in a row, `$2` apart, into `$3`.
copies_list() {
  printf '# %s copies of the res2 dragon in a row, %s apart, one floor under them\n[floor]\n' "$1" "$2" >"$3"
  for ((k = 0; k < $1; k++)); do
    printf '\n[[object]]\nname = "dragon%s"\nmesh = "%s"\ntranslation = [%s, 0.0, 0.0]\n' \
      "$k" "$(realpath "$A/meshes/dragon_vrip_res2.ply.gz")" "$(awk "BEGIN { print $2 * $k }")" >>"$3"
  done
}

for copies in 1 2 4; do
  list=$O/copies$copies.toml
  copies_list "$copies" 0.25 "$list"
  scene="$copies x res2"
  measure "$scene" "?" bake $NBF bake --scene-list "$list" --res 32 --rays-per-texel "$RAYS" --out "$O/copies$copies"
  v=0
  for b in "$O/copies$copies"/*.bake; do v=$((v + $(vertices_of "$b"))); done
  sed -i "s/| $scene | ? |/| $scene | $v |/" "$table"
  measure "$scene" "$v" export $NBF export --model "$MODEL" --scene-list "$list" --bakes "$O/copies$copies" \
    --out "$O/copies$copies-blobs"
  measure "$scene" "$v" eval $NBF eval --scene-list "$list" --bakes "$O/copies$copies" \
    --blobs "$O/copies$copies-blobs" --maps "${MAPS[@]}" --sheet-only --out "$O/eval-copies$copies"
done
for copies in 2 4; do
  list=$O/spread$copies.toml
  copies_list "$copies" 2.5 "$list"
  scene="$copies x res2, spread"
  measure "$scene" "?" bake $NBF bake --scene-list "$list" --res 32 --rays-per-texel "$RAYS" --out "$O/spread$copies"
  v=0
  for b in "$O/spread$copies"/*.bake; do v=$((v + $(vertices_of "$b"))); done
  sed -i "s/| $scene | ? |/| $scene | $v |/" "$table"
done
echo "table: $table"
