"""Paired differences of several `pace study` folders pooled over all their seeds.

    python3 docs/results/2026-12-24-confirmation/pool.py docs/results/2026-12-24-study,docs/results/2026-12-24-confirmation \
        pace:sft,pace:filtered-bc,pace:filtered-bc-latest

For each pair a:b, the per-seed difference of successes (each study's 300 development trials
per policy), its mean and standard error in points, the signs, and the exact two-sided
sign-flip p over all 2^n sign patterns: a dynamic programme over the integer sums, so thirty
seeds cost nothing. The studies must hold different seeds (each seed is one paired block).
"""
import json
import math
import sys
from collections import defaultdict


def successes(folder):
    study = json.load(open(folder + "/study.json"))
    return {m["method"]: (m["successes"], m["trials"]) for m in study["methods"]}, study["seeds"]


def sign_flip_p(d):
    counts = {0: 1}  # sum of +-d_i -> number of sign patterns
    for x in d:
        nxt = defaultdict(int)
        for s, c in counts.items():
            nxt[s + x] += c
            nxt[s - x] += c
        counts = nxt
    observed = abs(sum(d))
    return sum(c for s, c in counts.items() if abs(s) >= observed) / 2 ** len(d)


folders = sys.argv[1].split(",")
studies = [successes(f) for f in folders]
seeds = [s for _, ss in studies for s in ss]
if len(set(seeds)) != len(seeds):
    sys.exit("pool.py: the studies share seeds")
for pair in sys.argv[2].split(","):
    a, b = pair.split(":")
    d, trials = [], None
    for methods, _ in studies:
        (sa, ta), (sb, tb) = methods[a], methods[b]
        trials = ta
        d += [x - y for x, y in zip(sa, sb)]
    n = len(d)
    mean = sum(d) / n
    se = math.sqrt(sum((x - mean) ** 2 for x in d) / (n - 1) / n)
    pos, neg = sum(x > 0 for x in d), sum(x < 0 for x in d)
    scale = 100.0 / trials
    print(f"{a} - {b}: {n} seeds, {mean * scale:+.2f} +- {se * scale:.2f} points, "
          f"{pos}/{neg}/{n - pos - neg}, sign-flip p {sign_flip_p(d):.2g}")
