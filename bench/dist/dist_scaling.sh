#!/usr/bin/env bash
# Side-by-side: critic and policy training at 1 and 2 ranks (`pace launch`) on this machine,
# and the gradient all-reduce time per step. Speed is measured here, never in a test.
#
#   bench/dist/dist_scaling.sh [build dir] [repeats]
#
# Prints one line per run and the medians. Both ranks share the machine's cores: each rank
# gets one intra-op thread (OMP_NUM_THREADS=1), the one-process run too, so "2 ranks" means
# both cores and "1 rank" one.
set -euo pipefail
build=${1:-build}
repeats=${2:-3}
pace="$build/pace"
work=$(mktemp -d /tmp/pace_dist_bench.XXXXXX)
trap 'rm -rf "$work"' EXIT
export OMP_NUM_THREADS=1

"$pace" --log-level warn sim collect --tasks 0,1 --episodes 8 --policy expert --noise 0.3 --seed 1 --obs state \
  --out "$work/demos.h5" >/dev/null
cat >"$work/bench.toml" <<'TOML'
[policy]
steps = 200
batch_size = 256
[critic]
stage1_epochs = 3
stage2_epochs = 1
patience = 100
TOML
frames=$("$pace" data inspect "$work/demos.h5" --json | python3 -c 'import json,sys; print(json.load(sys.stdin)["frames"])')

port=$((29700 + RANDOM % 200))
run_policy() {  # ranks -> "train_s all_reduce_s"
  "$pace" launch --nproc "$1" --master-port "$port" -- --log-level warn policy train --data "$work/demos.h5" \
    --objective sft --config "$work/bench.toml" --out "$work/p$1.pt" --json 2>/dev/null |
    python3 -c 'import json,sys; j=json.loads(sys.stdin.read().strip().splitlines()[-1]); print(j["train_s"], j["all_reduce_s"], j["steps"])'
  rm -f "$work/p$1.pt"
}
run_critic() {  # ranks -> "wall_s all_reduce_s steps" (wall: the whole command, loading included)
  local start end out
  start=$(date +%s.%N)
  out=$("$pace" launch --nproc "$1" --master-port "$port" -- --log-level warn critic train --data "$work/demos.h5" \
    --config "$work/bench.toml" --out "$work/c$1.pt" 2>/dev/null)
  end=$(date +%s.%N)
  python3 - "$start" "$end" "$out" <<'PY'
import re, sys
start, end, out = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
m = re.search(r"([0-9.]+) s in the gradient all-reduce over (\d+) steps", out)
print(f"{end - start:.3f}", m.group(1) if m else 0.0, m.group(2) if m else 0)
PY
  rm -f "$work/c$1.pt"
}
median() { sort -g | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }

echo "machine: $(nproc --all) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), load $(cut -d' ' -f1-3 /proc/loadavg)"
echo "data: $frames frames; policy: 200 steps of batch 256; critic: 3 + 1 epochs"
for what in policy critic; do
  for ranks in 1 2; do
    : >"$work/times"
    : >"$work/reduce"
    for _ in $(seq "$repeats"); do
      read -r t r s < <(run_$what "$ranks")
      echo "$what ranks=$ranks train_s=$t all_reduce_s=$r steps=$s"
      echo "$t" >>"$work/times"
      python3 -c "print($r / max($s, 1) * 1000)" >>"$work/reduce"
    done
    t=$(median <"$work/times")
    if [ "$what" = policy ]; then
      rate="$(python3 -c "print(f'{200 * 256 / $t:.0f}')") chunks/s"
    else
      rate="$(python3 -c "print(f'{$frames * 4 / $t:.0f}')") frames/s (wall, loading included)"
    fi
    echo "== $what, $ranks rank(s): median $t s, $rate, all-reduce $(median <"$work/reduce") ms/step"
  done
done
