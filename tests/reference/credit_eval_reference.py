#!/usr/bin/python3
"""Independent check of the figures of `pace credit eval` (tests/eval/test_credit_eval.cpp).

Reads a CreditEvalResult JSON and recomputes from its per-frame values alone:
- the V credit, eq (10): s = V_t - [sum_{i<k} gamma^i + gamma^k B], k = min(H, T - t);
- the V-based labels: per task, positive if s >= quantile(s, 1 - q_pos), else negative if
  s <= quantile(s, q_neg) (numpy.quantile's default "linear" method when numpy is there,
  else that rule written out: h = (n - 1) q between order statistics);
- per task and overall (pooled): MAE of C_hat / C_raw against V and y, of y against V;
  Spearman's rho as the Pearson correlation of average ranks (ties share the mean rank);
  the precision of the labels' positives and negatives against the V-based labels.
Exits 1 and prints every mismatch when a figure differs from the JSON by more than 1e-9.

Run:  /usr/bin/python3 tests/reference/credit_eval_reference.py result.json   (stdlib; numpy optional)
"""
import json
import math
import sys

try:
    import numpy as np
except ImportError:  # pragma: no cover
    np = None


def quantile(values, q):
    if np is not None:
        return float(np.quantile(np.array(values, dtype=float), q))
    x = sorted(values)
    h = (len(x) - 1) * q
    lo = math.floor(h)
    hi = min(lo + 1, len(x) - 1)
    return x[lo] + (h - lo) * (x[hi] - x[lo])


def ranks(values):
    order = sorted(range(len(values)), key=lambda i: values[i])
    r = [0.0] * len(values)
    i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and values[order[j + 1]] == values[order[i]]:
            j += 1
        for m in range(i, j + 1):
            r[order[m]] = (i + j) / 2.0 + 1.0
        i = j + 1
    return r


def spearman(a, b):
    if len(a) < 2:
        return None
    ra, rb = ranks(a), ranks(b)
    ma, mb = sum(ra) / len(ra), sum(rb) / len(rb)
    sab = sum((x - ma) * (y - mb) for x, y in zip(ra, rb))
    saa = sum((x - ma) ** 2 for x in ra)
    sbb = sum((y - mb) ** 2 for y in rb)
    if saa <= 0 or sbb <= 0:
        return None
    return sab / math.sqrt(saa * sbb)


def mae(a, b):
    return sum(abs(x - y) for x, y in zip(a, b)) / len(a) if a else None


def main(path):
    r = json.load(open(path))
    gamma, H = r["gamma"], r["options"]["horizon"]
    q_pos, q_neg = r["options"]["q_pos"], r["options"]["q_neg"]
    frames = r["frames"]
    problems = []

    def close(what, mine, theirs):
        if mine is None or theirs is None:
            if mine is not theirs and not (mine is None and theirs is None):
                problems.append(f"{what}: reference {mine}, pace {theirs}")
        elif abs(mine - theirs) > 1e-9 * max(1.0, abs(mine)):
            problems.append(f"{what}: reference {mine!r}, pace {theirs!r}")

    for f in frames:
        k = min(H, f["length"] - f["frame"])
        s = f["value_mc"] - (sum(gamma ** i for i in range(k)) + gamma ** k * f["bootstrap_mc"])
        f["ref_credit_mc"] = s
        close(f"credit_mc {f['episode']}#{f['frame']}", s, f["credit_mc"])
    by_task = {}
    for f in frames:
        by_task.setdefault(f["task_id"], []).append(f)
    for task, fs in by_task.items():
        s = [f["ref_credit_mc"] for f in fs]
        tau_pos, tau_neg = quantile(s, 1 - q_pos), quantile(s, q_neg)
        for f in fs:
            f["ref_label_mc"] = 1 if f["ref_credit_mc"] >= tau_pos else 2 if f["ref_credit_mc"] <= tau_neg else 0
            if f["ref_label_mc"] != f["label_mc"]:
                problems.append(f"label_mc {f['episode']}#{f['frame']}: reference {f['ref_label_mc']}, pace {f['label_mc']}")

    def check_group(name, fs, g):
        col = lambda key: [f[key] for f in fs]
        close(name + " mae_hat_mc", mae(col("cost_hat"), col("value_mc")), g["mae_hat_mc"])
        close(name + " mae_raw_mc", mae(col("cost_raw"), col("value_mc")), g["mae_raw_mc"])
        close(name + " mae_hat_realised", mae(col("cost_hat"), col("realised")), g["mae_hat_realised"])
        close(name + " mae_raw_realised", mae(col("cost_raw"), col("realised")), g["mae_raw_realised"])
        close(name + " mae_realised_mc", mae(col("realised"), col("value_mc")), g["mae_realised_mc"])
        close(name + " credit_spearman", spearman(col("credit_critic"), col("ref_credit_mc")), g["credit_spearman"])
        for label, key in [(1, "positive_precision"), (2, "negative_precision")]:
            labelled = [f for f in fs if f["label"] == label]
            agree = [f for f in labelled if f["ref_label_mc"] == label]
            close(name + " " + key, len(agree) / len(labelled) if labelled else None, g[key])
        if g["frames"] != len(fs):
            problems.append(f"{name} frames: reference {len(fs)}, pace {g['frames']}")

    tasks = {g["task_id"]: g for g in r["tasks"]}
    if sorted(tasks) != sorted(by_task):
        problems.append(f"tasks: reference {sorted(by_task)}, pace {sorted(tasks)}")
    for task, fs in by_task.items():
        if task in tasks:
            check_group(f"task {task}", fs, tasks[task])
    check_group("overall", frames, r["overall"])
    for p in problems:
        print(p)
    print(f"credit_eval_reference: {len(frames)} frames, {len(problems)} mismatches")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
