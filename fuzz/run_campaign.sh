#!/usr/bin/env bash
# Builds the libFuzzer harnesses (clang, a build folder of their own), writes their seed
# corpora with the project's own writers, and fuzzes each harness in turn.
#
#   fuzz/run_campaign.sh                 # CI: 300 inputs per harness, at most 25 s each
#   fuzz/run_campaign.sh -1 600          # a long campaign: 10 minutes per harness
#
# A harness fails on a signal in the reading process, an exception other than pace::Error,
# an input that takes over 20 s, or a sanitizer report; the campaign then exits non-zero and
# names the saved input (fuzz-artifacts/). The corpus grows in fuzz-corpus/ (not committed).
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-300}
seconds=${2:-25}
# The bounded campaign mutates from a fixed seed, so that CI answers the same for the same
# commit (with a random one, CI failed once on a finding the long campaign had made); a long campaign
# (runs = -1) draws a fresh seed each time, to explore. PACE_FUZZ_SEED overrides both.
if [ "$runs" = "-1" ]; then seed=${PACE_FUZZ_SEED:-0}; else seed=${PACE_FUZZ_SEED:-1}; fi
build=${PACE_FUZZ_BUILD:-build-fuzz}

cmake -S fuzz -B "$build" -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang >/dev/null
cmake --build "$build" -j"${JOBS:-2}" >/dev/null

seeds=$(mktemp -d)
trap 'rm -rf "$seeds"' EXIT
"$build"/make_seeds "$seeds"
mkdir -p fuzz-corpus/store fuzz-corpus/labels fuzz-corpus/config fuzz-artifacts
cp -n "$seeds"/store/* fuzz-corpus/store/
cp -n "$seeds"/labels/* fuzz-corpus/labels/
cp -n configs/*.toml fuzz-corpus/config/

# The metadata walk's own time limit stays under libFuzzer's, so that a walk that loops is
# reported by the reader (as "corrupt HDF5 file"), not as a hang of the harness.
export PACE_HDF5_CHECK_TIMEOUT_S=5
export ASAN_OPTIONS=detect_leaks=0
status=0
for harness in store labels config; do
  start=$(date +%s)
  if "$build"/fuzz_$harness -seed="$seed" -runs="$runs" -max_total_time="$seconds" -timeout=20 -rss_limit_mb=2048 \
      -print_final_stats=1 -artifact_prefix=fuzz-artifacts/$harness- fuzz-corpus/$harness \
      >fuzz-artifacts/$harness.log 2>&1; then
    echo "fuzz_$harness: ok, $(grep -o 'stat::number_of_executed_units: *[0-9]*' fuzz-artifacts/$harness.log |
      grep -o '[0-9]*$') inputs in $(($(date +%s) - start)) s"
  else
    status=1
    echo "fuzz_$harness: FAILED; last lines of fuzz-artifacts/$harness.log:"
    tail -n 25 fuzz-artifacts/$harness.log
  fi
done
exit $status
