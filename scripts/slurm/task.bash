# Sourced by the array tasks (bake-shard.sbatch, export-object.sbatch) and by the
# submitters (bake.sh, export.sh). farm_task runs one task's command and, when it
# fails, requeues the task through Slurm, up to NBF_FARM_ATTEMPTS runs in all
# (default 3); NBF_FARM_FAIL_TASK=I makes task I fail on its first run: the tests'
# fault injection. farm_job_state and farm_incomplete_tasks say how a job ended
# (sbatch --wait says 0 for a job cancelled before it ran).
#
#   farm_task WHAT COMMAND...
farm_task() {
  local what=$1
  shift
  local i=$SLURM_ARRAY_TASK_ID run=$((${SLURM_RESTART_COUNT:-0} + 1)) status=0
  echo "nbf farm: $what (task $i of $SLURM_ARRAY_TASK_COUNT), run $run, on $(hostname -s)"
  if [ "${NBF_FARM_FAIL_TASK:-}" = "$i" ] && [ "$run" -eq 1 ]; then
    echo "nbf farm: fault injected into task $i (NBF_FARM_FAIL_TASK)"
    status=1
  else
    "$@" || status=$?
  fi
  if [ "$status" -ne 0 ]; then
    if [ "$run" -lt "${NBF_FARM_ATTEMPTS:-3}" ]; then
      echo "nbf farm: task $i failed (exit $status): requeued"
      scontrol requeue "${SLURM_ARRAY_JOB_ID}_${i}"
    else
      echo "nbf farm: task $i failed (exit $status) on its last run"
    fi
  fi
  return "$status"
}

# The state of job `$1` (`sbatch --parsable` output: "ID" or "ID;CLUSTER").
farm_job_state() {
  scontrol show job "${1%%;*}" -o 2>/dev/null | grep -o 'JobState=[A-Z_]*' | head -1 | cut -d= -f2 || true
}

# The tasks of array job `$1` that did not complete, space-separated.
farm_incomplete_tasks() {
  scontrol show job "${1%%;*}" -o 2>/dev/null | grep -v 'JobState=COMPLETED' | grep -o 'ArrayTaskId=[0-9]*' |
    cut -d= -f2 | tr '\n' ' ' || true
}
