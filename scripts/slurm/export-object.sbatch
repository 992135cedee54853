#!/usr/bin/env bash
# One task of an export array job: the object on line $SLURM_ARRAY_TASK_ID + 1 of a
# scene list (a bake file per line), exported as OUT_DIR/NAME.nbf, NAME the bake's file
# name without .bake; `nbf export` fine-tunes it on its own bake by default. A failed
# task is requeued (task.bash). Submitted by scripts/slurm/export.sh, which sets
# NBF_FARM_SCRIPTS; see docs/FARM.md.
#
#   sbatch --array=0-(objects-1) export-object.sbatch LIST OUT_DIR NBF_EXPORT_OPTIONS...
#SBATCH --job-name=nbf-export
#SBATCH --requeue
#SBATCH --open-mode=append
set -uo pipefail
# shellcheck source=task.bash
source "$NBF_FARM_SCRIPTS/task.bash"
list=$1
out_dir=$2
shift 2
bake=$(grep -v -e '^[[:space:]]*$' -e '^#' "$list" | sed -n "$((SLURM_ARRAY_TASK_ID + 1))p")
name=$(basename "$bake" .bake)
farm_task "export $name" "${NBF:-nbf}" export --scene "$bake" --out "$out_dir/$name.nbf" "$@"
