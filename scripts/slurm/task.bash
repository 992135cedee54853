# Sourced by the array tasks (bake-shard.sbatch, export-object.sbatch): runs one
# task's command and, when it fails, requeues the task through Slurm, up to
# NBF_FARM_ATTEMPTS runs in all (default 3). NBF_FARM_FAIL_TASK=I makes task I fail
# on its first run: the tests' fault injection.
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
