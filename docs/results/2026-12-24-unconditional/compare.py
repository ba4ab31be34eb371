#!/usr/bin/env python3
"""Paired comparison of methods across two `pace study` folders run on the same training seeds
and development states (development/<method>.json per seed): per pair the per-seed differences
in points, their mean +- SE, the +/-/0 counts and the exact two-sided sign-flip p-value.

    compare.py STUDY_A STUDY_B B:pace,A:pace B:pace,A:filtered-bc-latest ...

A pair is LEFT,RIGHT (the difference LEFT - RIGHT), each FOLDER_LETTER:METHOD; the seeds used are those finished in both folders."""
import itertools
import json
import math
import os
import sys


def results(folder):
    out = {}
    for name in os.listdir(folder):
        if not name.startswith("seed_"):
            continue
        dev = os.path.join(folder, name, "development")
        if not os.path.exists(os.path.join(folder, name, "seed_done.json")):
            continue
        seed = int(name[5:])
        for f in os.listdir(dev):
            if f.endswith(".json"):
                j = json.load(open(os.path.join(dev, f)))
                out.setdefault(seed, {})[j["method"]] = 100.0 * j["successes"] / j["trials"]
    return out


def sign_flip_p(d):
    d = [x for x in d if x != 0]
    if not d:
        return 1.0
    observed = abs(sum(d))
    hits = sum(1 for signs in itertools.product((1, -1), repeat=len(d))
               if abs(sum(s * x for s, x in zip(signs, d))) >= observed - 1e-9)
    return hits / 2 ** len(d)


def main():
    folders = {"A": results(sys.argv[1]), "B": results(sys.argv[2])}
    seeds = sorted(set(folders["A"]) & set(folders["B"]))
    print("seeds:", ",".join(map(str, seeds)))
    methods = sorted({(k, m) for k, r in folders.items() for s in seeds for m in r[s]})
    for k, m in methods:
        v = [folders[k][s][m] for s in seeds]
        mean = sum(v) / len(v)
        se = math.sqrt(sum((x - mean) ** 2 for x in v) / (len(v) - 1) / len(v)) if len(v) > 1 else float("nan")
        print(f"{k}:{m:<20} {mean:5.1f} +- {se:3.1f}   " + " ".join(f"{x:5.1f}" for x in v))
    for pair in sys.argv[3:]:
        left, right = pair.split(",")
        (ka, ma), (kb, mb) = left.split(":"), right.split(":")
        d = [folders[ka][s][ma] - folders[kb][s][mb] for s in seeds]
        mean = sum(d) / len(d)
        se = math.sqrt(sum((x - mean) ** 2 for x in d) / (len(d) - 1) / len(d)) if len(d) > 1 else float("nan")
        plus, minus = sum(x > 0 for x in d), sum(x < 0 for x in d)
        print(f"{left + ' - ' + right:<44} {mean:+5.1f} +- {se:3.1f}  {plus}/{minus}/{len(d) - plus - minus}  "
              f"sign-flip p {sign_flip_p(d):.3f}   " + " ".join(f"{x:+5.1f}" for x in d))


if __name__ == "__main__":
    main()
