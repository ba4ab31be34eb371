#!/usr/bin/env python3
"""Independent reference values for tests/eval/test_statistics.cpp.

Python stdlib only. Numbers are parsed from decimal strings into exact Fractions, so ties
between differences such as 0.8 - 0.7 and 0.9 - 0.8 are exact here; every null distribution
is enumerated in full (all 2^n sign assignments) rather than computed by the C++ code's
dynamic programme or meet-in-the-middle. Fisher's test uses math.comb exactly.

Run:  python3 tests/reference/statistics_reference.py
and paste the printed values into the test (they are quoted there with this script's name).
"""
from fractions import Fraction
from itertools import product
from math import comb


def frac_list(text):
    return [Fraction(x) for x in text.split(",")]


def midranks(values):
    """Ranks 1..n of values ascending, ties get the average rank (exact Fractions)."""
    order = sorted(range(len(values)), key=lambda i: values[i])
    ranks = [Fraction(0)] * len(values)
    i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and values[order[j + 1]] == values[order[i]]:
            j += 1
        r = Fraction(i + 1 + j + 1, 2)
        for k in range(i, j + 1):
            ranks[order[k]] = r
        i = j + 1
    return ranks


def wilcoxon(a, b):
    d = [x - y for x, y in zip(a, b) if x != y]
    n = len(d)
    if n == 0:
        return Fraction(0), 0, Fraction(1)
    r = midranks([abs(x) for x in d])
    wp = sum(ri for ri, di in zip(r, d) if di > 0)
    wm = sum(ri for ri, di in zip(r, d) if di < 0)
    w = min(wp, wm)
    count = 0
    for signs in product((1, -1), repeat=n):
        p_sum = sum(ri for ri, s in zip(r, signs) if s > 0)
        m_sum = sum(ri for ri, s in zip(r, signs) if s < 0)
        if min(p_sum, m_sum) <= w:
            count += 1
    return w, n, Fraction(count, 2 ** n)


def signflip(a, b):
    d = [x - y for x, y in zip(a, b)]
    n = len(d)
    obs = abs(sum(d))
    count = 0
    for signs in product((1, -1), repeat=n):
        if abs(sum(s * x for s, x in zip(signs, d))) >= obs:
            count += 1
    return Fraction(count, 2 ** n)


def fisher(a, b, c, d):
    r1, r2, c1 = a + b, c + d, a + c
    n = r1 + r2
    lo, hi = max(0, c1 - r2), min(r1, c1)
    denom = comb(n, c1)
    probs = {x: Fraction(comb(r1, x) * comb(r2, c1 - x), denom) for x in range(lo, hi + 1)}
    obs = probs[a]
    limit = obs * (1 + Fraction(1, 10 ** 7))  # R's relative tolerance
    p = sum(v for v in probs.values() if v <= limit)
    odds = Fraction(a * d, b * c) if b * c else None
    return p, odds


def holm(p):
    m = len(p)
    order = sorted(range(m), key=lambda i: p[i])
    out = [None] * m
    running = Fraction(0)
    for j, i in enumerate(order):
        running = max(running, min(Fraction(1), (m - j) * p[i]))
        out[i] = running
    return out


def show(v):
    return f"{float(v):.17g}"


WILCOXON = {
    "paper_8_positive_2_ties": ("90,85,70,95,60,80,75,88,100,50", "80,80,60,90,40,75,70,80,100,50"),
    "decimal_ties_mixed": ("0.8,0.6,0.9,0.5,0.7,0.65,0.3,0.55,0.95,0.4",
                           "0.7,0.65,0.8,0.6,0.7,0.5,0.35,0.45,0.9,0.5"),
    "n15_ties": ("12,7,9,15,3,8,10,6,11,14,5,9,13,4,7",
                 "10,9,9,11,6,5,7,6,14,9,5,4,12,7,2"),
    "n12_one_negative": ("5,6,7,8,9,10,11,12,13,14,15,16", "4,4,4,4,4,4,4,4,4,4,4,30"),
}
SIGNFLIP = {
    "paper_9_positive": ("0.9,0.8,0.85,0.7,0.95,0.6,0.75,0.88,0.92", "0.8,0.7,0.8,0.6,0.9,0.5,0.7,0.8,0.9"),
    "mixed_10": ("0.5,0.7,0.2,0.9,0.4,0.6,0.3,0.8,0.55,0.65", "0.4,0.75,0.1,0.6,0.45,0.5,0.35,0.6,0.5,0.7"),
    "zeros_12": ("3,1,4,1,5,9,2,6,5,3,5,8", "3,2,3,1,4,7,2,6,6,1,5,5"),
}
FISHER = {
    "tea_3_1_1_3": (3, 1, 1, 3),
    "pooled_140_10_110_40": (140, 10, 110, 40),
    "zero_cell_10_0_3_7": (10, 0, 3, 7),
    "symmetric_2_3_3_2": (2, 3, 3, 2),
    "pooled_120_30_95_55": (120, 30, 95, 55),
}
HOLM = {
    "four_signflip": ["2/512", "2/512", "2/512", "2/512"],
    "mixed": ["0.01", "0.04", "0.03", "0.005"],
    "with_one": ["0.5", "1", "0.2", "0.001", "0.3"],
}

if __name__ == "__main__":
    for name, (a, b) in WILCOXON.items():
        w, n, p = wilcoxon(frac_list(a), frac_list(b))
        print(f"wilcoxon {name}: W={show(w)} n={n} p={p} = {show(p)}")
    for name, (a, b) in SIGNFLIP.items():
        p = signflip(frac_list(a), frac_list(b))
        print(f"signflip {name}: p={p} = {show(p)}")
    for name, t in FISHER.items():
        p, odds = fisher(*t)
        print(f"fisher {name}: p={show(p)} odds_ratio={'inf' if odds is None else show(odds)}")
    for name, ps in HOLM.items():
        adj = holm([Fraction(x) for x in ps])
        print(f"holm {name}: " + ",".join(show(x) for x in adj))
