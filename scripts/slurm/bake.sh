#!/usr/bin/env bash
# Bakes one mesh on a Slurm cluster: an array job of N shards, then their merge once
# every shard has succeeded (a job dependency, afterok). Waits for the merge and exits
# with its status. The shards and the jobs' logs go to OUT.shards/.
#
#   scripts/slurm/bake.sh --shards N --out OUT.bake [--sbatch "OPTIONS"] -- NBF_BAKE_OPTIONS...
#
# NBF_BAKE_OPTIONS are `nbf bake`'s (--mesh, --floor, --res, ...), without --out and
# --shard. The cluster's nodes run `$NBF` (default: nbf on their PATH) and must see
# the mesh and OUT's folder at the same paths (shared storage). --sbatch adds options
# to every submission (partition, memory, time). docs/FARM.md says how to size them.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
export NBF_FARM_SCRIPTS=$here
# shellcheck source=task.bash
source "$here/task.bash"
shards=
out=
extra=
while [ $# -gt 0 ]; do
  case "$1" in
    --shards) shards=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --sbatch) extra=$2; shift 2 ;;
    --) shift; break ;;
    -h | --help) sed -n 2,12p "$0"; exit 0 ;;
    *) echo "scripts/slurm/bake.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done
if ! [[ "$shards" =~ ^[1-9][0-9]*$ ]] || [ -z "$out" ]; then
  echo "scripts/slurm/bake.sh: --shards N (N >= 1) and --out are required (see --help)" >&2
  exit 2
fi
dir="$out.shards"
mkdir -p "$dir/logs"
dir=$(cd "$dir" && pwd)
# shellcheck disable=SC2086 # --sbatch holds several options
array=$(sbatch --parsable $extra --array="0-$((shards - 1))" --output="$dir/logs/bake-%A_%a.out" \
  "$here/bake-shard.sbatch" "$dir" "$@")
array=${array%%;*} # "ID;CLUSTER" on a multi-cluster setup
echo "bake: array job $array, $shards shards in $dir"
# shellcheck disable=SC2086
merge=$(sbatch --parsable --wait $extra --dependency="afterok:$array" --kill-on-invalid-dep=yes \
  --output="$dir/logs/merge-%j.out" "$here/merge.sbatch" "$out" "$dir" "$shards") || true
if [ "$(farm_job_state "$merge")" != COMPLETED ]; then
  failed=$(farm_incomplete_tasks "$array")
  echo "scripts/slurm/bake.sh: no merge (job $merge: $(farm_job_state "$merge")); shards that did not complete: ${failed:-none}; logs in $dir/logs/" >&2
  exit 1
fi
echo "bake: merged into $out"
