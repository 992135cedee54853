#!/usr/bin/env bash
# Fuzzes every cargo-fuzz target (or the ones named) for a time or a number of
# executions, with AddressSanitizer and libFuzzer's 2 GB memory limit (an allocation
# bomb is a finding), and prints each target's totals. Stops at the first finding; its
# input is then in fuzz/artifacts/TARGET/.
#
#   scripts/fuzz.sh [--seconds S | --runs N] [--sanitizer address|none] [TARGET...]
#
# Defaults: 60 seconds a target (what CI runs), AddressSanitizer. Logs go to
# fuzz/target/logs/TARGET.log; new inputs to fuzz/corpus/TARGET/ (ignored by git).
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
seconds=60
runs=
sanitizer=address
while [ $# -gt 0 ]; do
  case "$1" in
    --seconds) seconds=$2; shift 2 ;;
    --runs) runs=$2; shift 2 ;;
    --sanitizer) sanitizer=$2; shift 2 ;;
    -h | --help) sed -n 2,10p "$0"; exit 0 ;;
    -*) echo "scripts/fuzz.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
    *) break ;;
  esac
done
if ! command -v cargo-fuzz >/dev/null 2>&1; then
  # --debug: it only drives cargo, so a quicker unoptimized build is enough.
  cargo install cargo-fuzz --locked --debug
fi
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
  mapfile -t targets < <(cargo fuzz list)
fi
if [ -n "$runs" ]; then limit=(-runs="$runs"); what="$runs executions"; else limit=(-max_total_time="$seconds"); what="${seconds}s"; fi
mkdir -p target/logs
for target in "${targets[@]}"; do
  mkdir -p "corpus/$target"
  log="target/logs/$target.log"
  echo "--- $target: $what, sanitizer $sanitizer ($(date +%T))"
  status=0
  # RUSTC_BOOTSTRAP lets stable rustc take the -Zsanitizer flag cargo-fuzz passes.
  RUSTC_BOOTSTRAP=1 cargo fuzz run --sanitizer "$sanitizer" "$target" "corpus/$target" "seeds/$target" -- \
    "${limit[@]}" -rss_limit_mb=2048 -print_final_stats=1 >"$log" 2>&1 || status=$?
  grep -a -E '^(Done|stat::number_of_executed_units|stat::average_exec_per_sec|stat::new_units_added|stat::peak_rss_mb)' "$log" || true
  if [ "$status" -ne 0 ]; then
    tail -80 "$log"
    echo "fuzz target $target failed (exit $status): its input is in fuzz/artifacts/$target"
    exit 1
  fi
done
