#!/usr/bin/env bash
# The last step of a farm bake: joins SHARD_DIR's N shards into OUT with nbf merge,
# which refuses a missing or repeated shard by name. Submitted by
# scripts/slurm/bake.sh after the array job (afterok); see docs/FARM.md.
#
#   sbatch merge.sbatch OUT SHARD_DIR N
#SBATCH --job-name=nbf-merge
set -euo pipefail
out=$1
dir=$2
n=$3
shards=()
for ((i = 0; i < n; i++)); do
  shards+=("$(printf '%s/shard-%04d-of-%04d.bake' "$dir" "$i" "$n")")
done
"${NBF:-nbf}" merge --out "$out" "${shards[@]}"
