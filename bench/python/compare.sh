#!/usr/bin/env bash
# Issue 14's side-by-side: the C++ critic and policy benchmarks against the same models in
# Python PyTorch 1.13 (bench/python/side_by_side.py), interleaved for R rounds, one table of
# medians over the rounds. Ratio > 1: the C++ is faster (rates: C++ / Python; ms: Python / C++).
#
#   bench/python/compare.sh                         # 3 rounds, Google Benchmark's min time 0.5 s
#   bench/python/compare.sh --rounds 5 --min-time 1
#   bench/python/compare.sh --rounds 1 --min-time 0.05 --quick        # smoke run
#   bench/python/compare.sh --filter 'BM_CriticLabel' -- --critic-temporal centre
#
# Options:
#   --rounds R       rounds, each one run of both C++ benchmarks and of the Python script,
#                    the order alternating (C++ first in odd rounds); default 3
#   --min-time S     --benchmark_min_time for the C++ and --min-time (per timed run) for the
#                    Python script; default 0.5
#   --filter REGEX   a benchmark-name regex for both sides (Google Benchmark's --benchmark_filter,
#                    the script's --only; the C++ names carry a /real_time suffix, the Python
#                    ones do not); default ^BM_(Critic|TrainStep|Sample) (all but BM_Sgemm)
#   --threads LIST   the Python script's --threads (default 1,2); the C++ runs its own fixed
#                    argument lists, narrow them with --filter (e.g. '/1/|^BM_Sample')
#   --repeats N      the Python script's --repeats (default: its own, 5)
#   --quick          the Python script's --quick (one call per benchmark, no 100-step runs)
#   --build DIR      the CMake build folder (default build)
#   --out DIR        keep the raw JSON and logs there (default: a new folder under /tmp)
#   -- ARGS...       passed on to side_by_side.py
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
py=/usr/bin/python3

rounds=3
min_time=0.5
filter='^BM_(Critic|TrainStep|Sample)'
threads=1,2
repeats=
quick=
build="$root/build"
out=
extra=()
while [[ $# -gt 0 ]]; do
  case "$1" in
    --rounds) rounds="$2"; shift 2 ;;
    --min-time) min_time="$2"; shift 2 ;;
    --filter) filter="$2"; shift 2 ;;
    --threads) threads="$2"; shift 2 ;;
    --repeats) repeats="$2"; shift 2 ;;
    --quick) quick=1; shift ;;
    --build) build="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    --) shift; extra=("$@"); break ;;
    -h|--help) sed -n '2,/^set -euo/p' "$0" | sed '$d' | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "compare.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
done

critic_bin="$build/bench/critic/bench_critic"
policy_bin="$build/bench/policy/bench_policy"
for b in "$critic_bin" "$policy_bin"; do
  if [[ ! -x "$b" ]]; then
    echo "compare.sh: $b is missing: build the benchmarks first (make, or cmake --build build)" >&2
    exit 1
  fi
done
if ! "$py" -c 'import torch' 2>/dev/null; then
  echo "compare.sh: $py has no torch (Debian's python3-torch)" >&2
  exit 1
fi
if [[ -z "$out" ]]; then out="$(mktemp -d /tmp/pace_side_by_side.XXXXXX)"; fi
mkdir -p "$out"

py_args=(--threads "$threads" --min-time "$min_time" --only "$filter")
[[ -n "$repeats" ]] && py_args+=(--repeats "$repeats")
[[ -n "$quick" ]] && py_args+=(--quick)
py_args+=("${extra[@]}")

run_cpp() {  # round
  local r="$1" name bin
  for name in critic policy; do
    bin="$critic_bin"; [[ $name == policy ]] && bin="$policy_bin"
    echo "  C++ $name" >&2
    # A filter that matches nothing in one binary is fine: it writes nothing (and exits 0).
    "$bin" --benchmark_format=json --benchmark_min_time="$min_time" --benchmark_filter="$filter" \
      >"$out/cpp_${name}_$r.json" 2>"$out/cpp_${name}_$r.log" || {
        echo "compare.sh: $bin failed, see $out/cpp_${name}_$r.log" >&2; exit 1; }
  done
}

run_python() {  # round
  local r="$1"
  echo "  Python" >&2
  "$py" "$here/side_by_side.py" "${py_args[@]}" --json "$out/py_$r.json" >"$out/py_$r.log" 2>&1 || {
    echo "compare.sh: side_by_side.py failed, see $out/py_$r.log" >&2; tail -20 "$out/py_$r.log" >&2; exit 1; }
}

for ((r = 1; r <= rounds; r++)); do
  echo "round $r/$rounds" >&2
  if ((r % 2 == 1)); then run_cpp "$r"; run_python "$r"; else run_python "$r"; run_cpp "$r"; fi
done

"$py" - "$out" "$rounds" <<'EOF'
import glob, json, os, statistics, sys

out, rounds = sys.argv[1], int(sys.argv[2])
UNIT_MS = {"ns": 1e-6, "us": 1e-3, "ms": 1.0, "s": 1e3}
DESCRIBE = {
    "BM_CriticTrainStage1": lambda a: f"critic stage-1 step, {a[0]} thr",
    "BM_CriticTrainStage2": lambda a: f"critic stage-2 step, {a[0]} thr",
    "BM_CriticLabel": lambda a: f"critic labelling, {a[0]} thr, {a[1]} centres/pass",
    "BM_TrainStep": lambda a: f"policy training, {a[0]} thr, {a[1]} steps",
    "BM_Sample": lambda a: "policy sampling, " + ["unguided", "PR-CFG", "FACD"][int(a[0])] + ", 1 thr",
}

cpp, py, order, units = {}, {}, [], {}
context = None
for r in range(1, rounds + 1):
    for name in ("critic", "policy"):
        path = os.path.join(out, f"cpp_{name}_{r}.json")
        with open(path) as f:
            text = f.read()
        if not text.strip():  # the filter matched nothing in this binary
            continue
        d = json.loads(text)
        context = context or d.get("context")
        for b in d.get("benchmarks", []):
            if b.get("run_type", "iteration") != "iteration" or b.get("error_occurred"):
                continue
            n = b["name"].replace("/real_time", "")
            if n.startswith("BM_Sgemm"):
                continue
            if n.startswith("BM_Sample"):
                v, u = b["real_time"] * UNIT_MS[b.get("time_unit", "ns")], "ms"
            elif "frames_per_s" in b:
                v, u = b["frames_per_s"], "frames/s"
            elif "chunks/s" in b:
                v, u = b["chunks/s"], "chunks/s"
            else:
                continue
            cpp.setdefault(n, []).append(v)
            units[n] = u
            if n not in order:
                order.append(n)
    with open(os.path.join(out, f"py_{r}.json")) as f:
        d = json.load(f)
    meta = d["meta"]
    for n, res in d["results"].items():
        py.setdefault(n, []).append(res["median"])
        units.setdefault(n, res["unit"])
        if n not in order:
            order.append(n)

def fmt(v):
    return "-" if v is None else (f"{v:.2f}" if v < 100 else f"{v:.0f}")

print()
if context:
    print(f"C++: {context.get('num_cpus')} CPUs @ {context.get('mhz_per_cpu')} MHz, "
          f"load {', '.join(f'{x:.2f}' for x in context.get('load_avg', []))} at the first run")
print(f"Python: torch {meta['torch']}, BLAS {', '.join(os.path.basename(x) for x in meta['blas']) or '?'} "
      f"({os.path.dirname(meta['blas'][0]) if meta['blas'] else '?'}), repeats {meta['repeats']}, "
      f"min time {meta['min_time']} s{', quick' if meta['quick'] else ''}, critic temporal '{meta['critic_temporal']}'")
print(f"parameters (Python): critic {meta['parameters']['critic']}, policy {meta['parameters']['policy']}")
print(f"{rounds} round(s); medians over the rounds (each C++ value is Google Benchmark's rate over its "
      f"iterations, each Python value the median of its repeats)\n")
head = f"{'what':<44} {'benchmark':<26} {'unit':<9} {'C++':>10} {'Python':>10} {'ratio':>7}"
print(head)
print("-" * len(head))
for n in order:
    parts = n.split("/")
    what = DESCRIBE.get(parts[0], lambda a: parts[0])(parts[1:])
    c = statistics.median(cpp[n]) if n in cpp else None
    p = statistics.median(py[n]) if n in py else None
    ratio = None
    if c and p:
        ratio = p / c if units[n] == "ms" else c / p
    print(f"{what:<44} {n:<26} {units[n]:<9} {fmt(c):>10} {fmt(p):>10} {('-' if ratio is None else f'{ratio:.2f}x'):>7}")
print("\nratio: C++ speed over Python speed (for ms: Python ms over C++ ms); > 1 means the C++ is faster")
print(f"raw JSON and logs: {out}")
EOF
