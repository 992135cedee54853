#!/usr/bin/env bash
# Exports every object of a scene list on a Slurm cluster: one array task per object,
# each `nbf export` of its own bake (fine-tuned by default) into OUT_DIR/NAME.nbf.
# Waits for the array job and exits 0 only when every object's task completed.
#
#   scripts/slurm/export.sh --list LIST --out-dir DIR [--sbatch "OPTIONS"] -- NBF_EXPORT_OPTIONS...
#
# LIST holds one bake file per line (blank lines and lines starting with # skipped);
# NBF_EXPORT_OPTIONS are `nbf export`'s (--model is required), without --scene and --out.
# The nodes run `$NBF` (default: nbf on their PATH) and see LIST, the bakes, the model
# and DIR at the same paths (shared storage); see docs/FARM.md.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
export NBF_FARM_SCRIPTS=$here
# shellcheck source=task.bash
source "$here/task.bash"
list=
out_dir=
extra=
while [ $# -gt 0 ]; do
  case "$1" in
    --list) list=$2; shift 2 ;;
    --out-dir) out_dir=$2; shift 2 ;;
    --sbatch) extra=$2; shift 2 ;;
    --) shift; break ;;
    -h | --help) sed -n 2,12p "$0"; exit 0 ;;
    *) echo "scripts/slurm/export.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
if [ -z "$list" ] || [ -z "$out_dir" ] || [ ! -f "$list" ]; then
  echo "scripts/slurm/export.sh: --list (an existing file) and --out-dir are required (see --help)" >&2
  exit 2
fi
objects=$(grep -c -v -e '^[[:space:]]*$' -e '^#' "$list" || true)
if [ "$objects" -eq 0 ]; then
  echo "scripts/slurm/export.sh: $list names no bake" >&2
  exit 2
fi
mkdir -p "$out_dir/logs"
out_dir=$(cd "$out_dir" && pwd)
list=$(cd "$(dirname "$list")" && pwd)/$(basename "$list")
# shellcheck disable=SC2086 # --sbatch holds several options
array=$(sbatch --parsable --wait $extra --array="0-$((objects - 1))" --output="$out_dir/logs/export-%A_%a.out" \
  "$here/export-object.sbatch" "$list" "$out_dir" "$@") || true
failed=$(farm_incomplete_tasks "$array")
if [ -z "$array" ] || [ -n "$failed" ]; then
  echo "scripts/slurm/export.sh: objects (tasks) that did not complete: ${failed:-all}; logs in $out_dir/logs/" >&2
  exit 1
fi
echo "export: $objects objects into $out_dir"
