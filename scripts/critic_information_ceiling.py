#!/usr/bin/env python3
"""How much can a phase-progress correction gain on these episodes? (issue 10's diagnostic)

The GLC correction G([l_raw; z; p]) sees the base critic's output and the phase-progress
coordinate only. This estimates the most any such correction could gain on a set of
held-out episodes, by giving it the *privileged* phase and progress (perfect heads) and
fitting the best predictor from cells of those values: 2-fold cross-fitting by episode, cell
means of the realised target y (what an MSE-trained G converges to), scored in MAE as
Held-out and Boundary MAE (+-radius frames of a phase transition). Rows:

  raw critic C_raw / full critic C_hat     the critics' own predictions (labels files)
  cells(task, C_raw decile)                the binning's own cost, the baseline of the next row
  cells(task, C_raw decile, phase, prog)   a correction with perfect z and p
  cells(task, phase, progress)             the coordinate alone
  ... + elapsed t                          the same with the elapsed time, which no critic reads

Each input is a store and the labels of a raw critic on it (`pace credit label`), and
optionally a full critic's labels:

    python3 scripts/critic_information_ceiling.py eval.h5:labels_raw.h5[:labels_full.h5] ...
"""
import sys

import h5py
import numpy as np

RADIUS = 10


def boundary_mask(phase):
    mask = np.zeros(len(phase), bool)
    for t in range(1, len(phase)):
        if phase[t] >= 0 and phase[t - 1] >= 0 and phase[t] != phase[t - 1]:
            mask[max(0, t - RADIUS):t + RADIUS + 1] = True
    return mask


def load(specs):
    rows = []
    for spec in specs:
        parts = spec.split(":")
        if len(parts) not in (2, 3):
            sys.exit("%s: expected STORE:RAW_LABELS[:FULL_LABELS]" % spec)
        store, raw = h5py.File(parts[0], "r"), h5py.File(parts[1], "r")
        full = h5py.File(parts[2], "r") if len(parts) == 3 else None
        for name in raw["data"]:
            e = store["data"][name]
            phase = e["phase"][:].astype(int)
            progress = e["progress"][:] if "progress" in e else np.full(len(phase), np.nan)
            if "progress_external" in e:  # the final incomplete phase of a failure
                progress = np.where(np.isfinite(progress), progress, e["progress_external"][:])
            row = dict(episode=len(rows), task=int(e.attrs["task_id"]), phase=phase,
                       progress=np.nan_to_num(progress), boundary=boundary_mask(phase),
                       y=raw["data"][name]["cost_target"][:], raw=raw["data"][name]["cost_hat"][:],
                       t=np.arange(len(phase)))
            if full is not None:
                row["full"] = full["data"][name]["cost_hat"][:]
            rows.append(row)
    return rows


def cross_fitted_cell_means(y, keys, fold):
    pred = np.zeros_like(y)
    key = [tuple(k) for k in np.stack(keys, 1)]
    for f in (0, 1):
        sums = {}
        for k, v, train in zip(key, y, fold != f):
            if train:
                s = sums.setdefault(k, [0.0, 0])
                s[0] += v
                s[1] += 1
        fallback = y[fold != f].mean()
        for i in np.nonzero(fold == f)[0]:
            s = sums.get(key[i])
            pred[i] = s[0] / s[1] if s else fallback
    return pred


def main(specs):
    rows = load(specs)
    cat = lambda f: np.concatenate([r[f] for r in rows])
    per_frame = lambda f: np.concatenate([np.full(len(r["y"]), r[f]) for r in rows])
    y, raw, phase, progress, boundary, t = cat("y"), cat("raw"), cat("phase"), cat("progress"), cat("boundary"), cat("t")
    task, fold = per_frame("task"), per_frame("episode") % 2
    decile = lambda x: np.clip((x * 10).astype(int), 0, 9)
    raw_decile = np.digitize(raw, np.quantile(raw, np.linspace(0, 1, 11)[1:-1]))
    fit = lambda *keys: cross_fitted_cell_means(y, list(keys), fold)
    predictions = [("raw critic C_raw", raw)]
    if all("full" in r for r in rows):
        predictions.append(("full critic C_hat", cat("full")))
    predictions += [
        ("cells(task, C_raw decile)", fit(task, raw_decile)),
        ("cells(task, C_raw decile, phase, progress)", fit(task, raw_decile, phase, decile(progress))),
        ("cells(task, phase, progress)", fit(task, phase, decile(progress))),
        ("cells(task, phase, progress, elapsed t / 40)", fit(task, phase, decile(progress), t // 40)),
    ]
    print("%d episodes, %d frames, %d boundary frames" % (len(rows), len(y), boundary.sum()))
    for name, pred in predictions:
        err = np.abs(pred - y)
        print("%-46s Held-out MAE %7.1f   Boundary MAE %7.1f" % (name, err.mean(), err[boundary].mean()))


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
