#!/usr/bin/python3
"""Independent reference values for tests/credit/test_credit_labels.cpp.

- Thresholds: numpy.quantile with its default method ("linear"), which is the rule
  pace::linear_quantile documents.
- Credit, eq (10): written as the literal sum over the window, with the terminal cost of
  eq (1) standing in for C_hat at and past frame T, using exact Fractions.

Run:  /usr/bin/python3 tests/reference/credit_reference.py  (Debian python3-numpy)
and paste the printed values into the test (quoted there with this script's name).
"""
from fractions import Fraction

import numpy as np

CREDITS = [0.8, -1.25, 3.5, 0.0, 2.25, -0.5, 1.75, -2.0, 0.8, 4.0, -0.75, 1.0, 0.3]
LEVELS = [0.0, 0.1, 0.3, 0.5, 0.7, 0.75, 0.9, 1.0]


def credit(cost_hat, success, c_fail, gamma, horizon):
    T = len(cost_hat)
    c_term = Fraction(0) if success else Fraction(c_fail)
    gamma = Fraction(gamma)
    out = []
    for t in range(T):
        window = Fraction(0)
        for i in range(horizon):
            if t + i >= T:
                # past the end, the terminal cost stands in: the remaining window contributes
                # gamma^(T-t) c_term once, and no more survival cost
                break
            window += gamma ** i  # c_{t+i} = 1
        k = min(horizon, T - t)
        boot = Fraction(cost_hat[t + k]) if t + k < T else c_term
        window += gamma ** k * boot
        out.append(Fraction(cost_hat[t]) - window)
    return out


if __name__ == "__main__":
    for q in LEVELS:
        print(f"quantile q={q}: {np.quantile(np.array(CREDITS), q):.17g}")
    cost_hat = [Fraction(x) for x in ["12.5", "11", "10.25", "9", "7.5", "7", "4", "3.5", "1.25"]]
    for success, gamma, horizon in [(True, "0.9", 3), (False, "0.9", 3), (False, "1", 4), (True, "0.75", 12)]:
        s = credit(cost_hat, success, 30, Fraction(gamma), horizon)
        print(f"credit success={success} gamma={gamma} H={horizon} c_fail=30: " +
              ",".join(f"{float(x):.17g}" for x in s))
