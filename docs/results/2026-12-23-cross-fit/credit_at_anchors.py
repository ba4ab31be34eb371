# Spearman of a labels file's eq (10) credit with the Monte-Carlo credit at the anchors of a
# `pace credit eval --json` output: pooled, interior, within episodes (credits minus the
# episode's mean), with 1,000 bootstrap resamples of episodes. Needs python3-h5py and python3-scipy.
#   python3 credit_at_anchors.py credit_eval_mc.json labels.h5 [labels.h5 ...] [--mean]
import sys, json, numpy as np, h5py
from scipy.stats import spearmanr
ev = json.load(open(sys.argv[1]))
frames = ev["frames"]
def credit_at(path):
    f = h5py.File(path, "r")
    return np.array([f["data"][a["episode"]]["credit"][a["frame"]] for a in frames], dtype=float)
mc = np.array([a["credit_mc"] for a in frames])
eps = np.array([a["episode"] for a in frames]); inter = np.array([a["interior"] for a in frames])
def within(x):
    out = x.copy()
    for e in set(eps):
        m = eps == e; out[m] = x[m] - x[m].mean()
    return out
def stats(c, rng=np.random.default_rng(0), B=1000):
    r = lambda idx: (spearmanr(c[idx], mc[idx])[0], spearmanr(within(c)[idx], within(mc)[idx])[0])
    pooled, wi = r(np.arange(len(c)))
    ue = sorted(set(eps)); bs = []
    for _ in range(B):
        pick = rng.choice(len(ue), len(ue))
        idx = np.concatenate([np.where(eps == ue[i])[0] for i in pick])
        bs.append(r(idx))
    bs = np.array(bs)
    inter_rho = spearmanr(c[inter], mc[inter])[0]
    return pooled, np.percentile(bs[:, 0], [2.5, 97.5]), inter_rho, wi, np.percentile(bs[:, 1], [2.5, 97.5])
paths = [p for p in sys.argv[2:] if not p.startswith("--")]
cs = [credit_at(p) for p in paths]
if "--mean" in sys.argv:
    cs = [np.mean(cs, axis=0)]; paths = ["mean of %d" % len(paths)]
for p, c in zip(paths, cs):
    pooled, pci, ir, wi, wci = stats(c)
    print("%-28s pooled %.3f [%.2f, %.2f]  interior %.3f  within %.3f [%.2f, %.2f]" % (p.split("/")[-1], pooled, pci[0], pci[1], ir, wi, wci[0], wci[1]))
