#!/usr/bin/env bash
# A level on a Slurm cluster in one submission: every part of a scene list (its
# objects, then its floor) baked against the whole scene by one array job, then
# exported by a second, each task as soon as its own part's bake has succeeded (a
# job dependency, aftercorr). Waits for the exports and exits 0 only when every part
# was baked and exported. Bakes go to DIR/bakes/NAME.bake, blobs to
# DIR/blobs/NAME.nbf, the jobs' logs to DIR/logs/.
#
#   scripts/slurm/level.sh --scene-list LIST --out-dir DIR [--bake "NBF_BAKE_OPTIONS"] [--sbatch "OPTIONS"] -- NBF_EXPORT_OPTIONS...
#
# NBF_BAKE_OPTIONS are `nbf bake`'s (--res, --rays-per-texel, --seed); NBF_EXPORT_OPTIONS
# `nbf export`'s (--model is required), each without --scene-list, --object and --out.
# The nodes run `$NBF` (default: nbf on their PATH) and see LIST, its meshes, the
# model and DIR at the same paths (shared storage); see docs/FARM.md.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
export NBF_FARM_SCRIPTS=$here
# shellcheck source=task.bash
source "$here/task.bash"
list=
out_dir=
bake_options=
extra=
while [ $# -gt 0 ]; do
  case "$1" in
    --scene-list) list=$2; shift 2 ;;
    --out-dir) out_dir=$2; shift 2 ;;
    --bake) bake_options=$2; shift 2 ;;
    --sbatch) extra=$2; shift 2 ;;
    --) shift; break ;;
    -h | --help) sed -n 2,15p "$0"; exit 0 ;;
    *) echo "scripts/slurm/level.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
if [ -z "$list" ] || [ -z "$out_dir" ] || [ ! -f "$list" ]; then
  echo "scripts/slurm/level.sh: --scene-list (an existing file) and --out-dir are required (see --help)" >&2
  exit 2
fi
# nbf validates the list and says how many parts it has: one line "part I NAME: ..." each.
parts=$("${NBF:-nbf}" inspect "$list" | grep -c '^part ' || true)
if [ "$parts" -eq 0 ]; then
  echo "scripts/slurm/level.sh: $list has no part" >&2
  exit 2
fi
mkdir -p "$out_dir/logs" "$out_dir/bakes" "$out_dir/blobs"
out_dir=$(cd "$out_dir" && pwd)
list=$(cd "$(dirname "$list")" && pwd)/$(basename "$list")
# shellcheck disable=SC2086 # --sbatch and --bake hold several options
bake=$(sbatch --parsable $extra --job-name=nbf-level-bake --array="0-$((parts - 1))" \
  --output="$out_dir/logs/bake-%A_%a.out" "$here/level-part.sbatch" bake \
  --scene-list "$list" --out "$out_dir/bakes" $bake_options)
bake=${bake%%;*} # "ID;CLUSTER" on a multi-cluster setup
echo "level: bake array job $bake, $parts parts"
# shellcheck disable=SC2086
export=$(sbatch --parsable --wait $extra --job-name=nbf-level-export --array="0-$((parts - 1))" \
  --dependency="aftercorr:$bake" --kill-on-invalid-dep=yes --output="$out_dir/logs/export-%A_%a.out" \
  "$here/level-part.sbatch" export --scene-list "$list" --bakes "$out_dir/bakes" --out "$out_dir/blobs" "$@") || true
unbaked=$(farm_incomplete_tasks "$bake")
unexported=all
[ -z "$export" ] || unexported=$(farm_incomplete_tasks "$export")
if [ -n "$unbaked$unexported" ]; then
  echo "scripts/slurm/level.sh: parts (tasks) not baked: ${unbaked:-none}; not exported: ${unexported:-none}; logs in $out_dir/logs/" >&2
  exit 1
fi
echo "level: $parts parts baked into $out_dir/bakes and exported into $out_dir/blobs"
