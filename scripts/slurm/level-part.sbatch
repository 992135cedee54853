#!/usr/bin/env bash
# One task of a level's array job: `nbf STEP ARGS... --object $SLURM_ARRAY_TASK_ID`,
# part I of a scene list (its objects, then its floor) baked or exported. A failed
# task is requeued (task.bash). Submitted by scripts/slurm/level.sh, which sets
# NBF_FARM_SCRIPTS; see docs/FARM.md.
#
#   sbatch --array=0-(parts-1) level-part.sbatch bake|export NBF_OPTIONS...
#SBATCH --requeue
#SBATCH --open-mode=append
set -uo pipefail
# shellcheck source=task.bash
source "$NBF_FARM_SCRIPTS/task.bash"
step=$1
shift
farm_task "$step part $SLURM_ARRAY_TASK_ID" "${NBF:-nbf}" "$step" "$@" --object "$SLURM_ARRAY_TASK_ID"
