#!/bin/sh
# run_fuzz.sh BUILD_DIR SECONDS [TARGET...]: run each libFuzzer target of
# BUILD_DIR/fuzz for SECONDS (all three when none is named; with FUZZ_RUNS=N
# instead N inputs each from random seed 1: a run on a fresh corpus then
# tries nearly the same inputs on any machine at any speed, which suits
# make test; libFuzzer is not bit-for-bit repeatable), seeded from the
# goldens (fh_fuzz_seeds), and print per target its executions, coverage and
# crashes; exits non-zero when any target crashed, leaked, hung or failed an
# invariant. Everything it writes stays under BUILD_DIR: seeds in
# fuzz-seeds/, the growing corpus in fuzz-corpus/, each target's log and any
# crash input in fuzz-artifacts/<target>/.
set -u
build=$1
seconds=$2
shift 2
targets=${*:-fuzz_frame fuzz_calibration fuzz_device_command}
here=$(cd "$(dirname "$0")" && pwd)
bin=$build/fuzz

# Inputs up to a little over each decoder's bound: an oversized link frame;
# a whole record (24 KiB); a record written in chunks plus commands around it.
max_len() {
  case $1 in
    fuzz_frame) echo 12288 ;;
    fuzz_calibration) echo 24577 ;;
    *) echo 32768 ;;
  esac
}

rm -rf "$build/fuzz-seeds"
mkdir -p "$build/fuzz-seeds/fuzz_frame" "$build/fuzz-seeds/fuzz_calibration" \
  "$build/fuzz-seeds/fuzz_device_command"
"$bin/fh_fuzz_seeds" "$here/../tests/golden" "$build/fuzz-seeds" || exit 1

failed=0
printf '%-22s %12s %8s %8s %8s  %s\n' target executions cov ft crashes artifacts
for t in $targets; do
  corpus=$build/fuzz-corpus/$t
  artifacts=$build/fuzz-artifacts/$t
  mkdir -p "$corpus" "$artifacts"
  rm -f "$artifacts"/crash-* "$artifacts"/leak-* "$artifacts"/timeout-* "$artifacts"/oom-*
  log=$artifacts/fuzz.log
  if [ -n "${FUZZ_RUNS:-}" ]; then
    budget="-runs=$FUZZ_RUNS -seed=1"
  else
    budget="-max_total_time=$seconds"
  fi
  # shellcheck disable=SC2086
  "$bin/$t" $budget -max_len="$(max_len "$t")" -timeout=10 \
    -print_final_stats=1 -artifact_prefix="$artifacts/" "$corpus" "$build/fuzz-seeds/$t" \
    >"$log" 2>&1
  rc=$?
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -n 1)
  cov=$(grep -o ' cov: [0-9]*' "$log" | tail -n 1 | tr -dc 0-9)
  ft=$(grep -o ' ft: [0-9]*' "$log" | tail -n 1 | tr -dc 0-9)
  found=$(ls "$artifacts" | grep -c -E '^(crash|leak|timeout|oom)-')
  if [ "$rc" -ne 0 ] && [ "$found" -eq 0 ]; then found=1; fi  # e.g. failed to start
  printf '%-22s %12s %8s %8s %8s  %s\n' "$t" "${execs:-?}" "${cov:-?}" "${ft:-?}" "$found" \
    "$artifacts/"
  if [ "$found" -ne 0 ]; then
    failed=1
    grep -m 3 -E 'ERROR|invariant failed|runtime error' "$log" | sed 's/^/    /'
  fi
done
exit $failed
