#!/usr/bin/env bash
# Outputs that a behaviour-preserving restructuring must leave byte-identical: run it with the
# program built before the change and after, then `diff -r` the two folders.
#   bash scripts/golden_outputs.sh build-before/pace golden-before
#   bash scripts/golden_outputs.sh build/pace golden-after && diff -r golden-before golden-after
# It runs `pace loop` on configs/quick.toml (its report), `pace credit eval --json` on that
# run's round-1 rollouts, and one- and two-rank `pace sim collect` and `pace policy eval`.
# HDF5 stores are compared by a text digest of every group, attribute and dataset (the files
# carry object timestamps, so their bytes differ run to run).
set -euo pipefail
PACE=$(realpath "$1")
OUT=$2
cd "$(dirname "$0")/.."
rm -rf "$OUT"
mkdir -p "$OUT"
dump() {
  /usr/bin/python3 - "$1" > "$2" <<'PY'
import sys, h5py, hashlib
def attrs(o):
    return {k: (v.tobytes().hex() if hasattr(v, 'tobytes') else repr(v)) for k, v in sorted(o.attrs.items())}
with h5py.File(sys.argv[1], 'r') as f:
    def visit(name, o):
        if isinstance(o, h5py.Dataset):
            print(name, o.dtype, o.shape, hashlib.sha256(o[()].tobytes() if o.shape != () else repr(o[()]).encode()).hexdigest(), attrs(o))
        else:
            print(name, attrs(o))
    print('/', attrs(f))
    f.visititems(visit)
PY
}

"$PACE" loop --config configs/quick.toml --out "$OUT/run" > "$OUT/loop.txt" 2>/dev/null
cp "$OUT/run/report.md" "$OUT/report.md"
round="$OUT/run/pace/seed_0/round_1"
policy="$OUT/run/shared/seed_0/round_0/policy.pt"
"$PACE" credit eval --critic "$round/critic.pt" --policy "$policy" --data "$round/rollouts.h5" \
  --frames-per-episode 3 --rollouts 2 --threads 2 --json > "$OUT/credit_eval.json" 2>/dev/null

for ranks in 1 2; do
  launch=("$PACE")
  if [ "$ranks" -gt 1 ]; then launch=("$PACE" launch --nproc "$ranks" --); fi
  "${launch[@]}" sim collect --tasks 0,3 --episodes 3 --policy expert --noise 0.3 --seed 4 \
    --out "$OUT/expert_r$ranks.h5" > /dev/null 2>&1
  "${launch[@]}" sim collect --tasks 0,3 --episodes 3 --policy "$policy" --seed 4 \
    --out "$OUT/policy_r$ranks.h5" > /dev/null 2>&1
  "${launch[@]}" policy eval --policy "$policy" --tasks 0,3 --trials 3 --seed 2 --json \
    > "$OUT/eval_r$ranks.json" 2>/dev/null
  for f in "$OUT"/expert_r$ranks.h5 "$OUT"/policy_r$ranks.h5; do dump "$f" "$f.txt"; rm "$f"; done
done
rm -rf "$OUT/run"
echo "golden outputs in $OUT"
