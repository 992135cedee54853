#!/usr/bin/env bash
# One task of a bake array job: shard $SLURM_ARRAY_TASK_ID of $SLURM_ARRAY_TASK_COUNT of
# one mesh, written as SHARD_DIR/shard-I-of-N.bake (atomically: nbf writes a temporary
# file, then renames it). A failed task is requeued (task.bash). Submitted by
# scripts/slurm/bake.sh, which sets NBF_FARM_SCRIPTS; see docs/FARM.md.
#
#   sbatch --array=0-(N-1) bake-shard.sbatch SHARD_DIR NBF_BAKE_OPTIONS...
#SBATCH --job-name=nbf-bake
#SBATCH --requeue
#SBATCH --open-mode=append
set -uo pipefail
# shellcheck source=task.bash
source "$NBF_FARM_SCRIPTS/task.bash"
dir=$1
shift
i=$SLURM_ARRAY_TASK_ID
n=$SLURM_ARRAY_TASK_COUNT
out=$(printf '%s/shard-%04d-of-%04d.bake' "$dir" "$i" "$n")
farm_task "bake shard $i of $n" "${NBF:-nbf}" bake "$@" --shard "$i/$n" --out "$out"
