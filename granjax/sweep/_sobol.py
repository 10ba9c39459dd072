"""Sobol sensitivity indices from a Saltelli design, with bootstrap intervals.

For outputs ``f_A, f_B, f_ABi`` on the blocks of :func:`granjax.sweep._designs.saltelli`
(``n`` rows each) and ``V = Var([f_A, f_B])``:

* first order (Saltelli et al. 2010, Eq. (b) of their Table 2):
  ``S_i = mean(f_B (f_ABi - f_A)) / V``;
* total (Jansen 1999): ``ST_i = mean((f_A - f_ABi)^2) / (2 V)``.

Confidence intervals are percentile bootstrap intervals over the ``n`` base rows
(resampled together across blocks, as the estimators pair them).
"""

from __future__ import annotations

import numpy as np


def _split(y, n, d):
    y = np.asarray(y)
    if y.shape[0] != n * (d + 2):
        raise ValueError(f"Sobol indices: {y.shape[0]} outputs for a Saltelli design of n = {n}, d = {d} "
                         f"(expected n (d + 2) = {n * (d + 2)})")
    return y[:n], y[n:2 * n], y[2 * n:].reshape(d, n, *y.shape[1:])


def _estimate(fA, fB, fAB):
    """Estimators over the base-row axis 0 (``fA, fB``: (n, ...); ``fAB``: (d, n, ...))."""
    var = np.var(np.concatenate([fA, fB], axis=0), axis=0)
    first = np.mean(fB[None] * (fAB - fA[None]), axis=1) / var
    total = 0.5 * np.mean((fA[None] - fAB) ** 2, axis=1) / var
    return first, total


def sobol_indices(y, n, d, bootstrap=200, confidence=0.95, seed=0) -> dict:
    """First-order and total indices of outputs ``y`` ((n (d+2),) or (n (d+2), k)) on a
    Saltelli design. Returns ``S1, ST`` ((d,) or (d, k)) with their bootstrap intervals
    ``S1_lo, S1_hi, ST_lo, ST_hi`` and ``S1_se, ST_se`` (bootstrap standard deviations).

    A zero-variance output has no indices: they are NaN, and so marked by ``var = 0``.
    """
    fA, fB, fAB = _split(np.asarray(y, dtype=float), n, d)
    if not np.all(np.isfinite(fA)) or not np.all(np.isfinite(fB)) or not np.all(np.isfinite(fAB)):
        raise ValueError("Sobol indices: outputs contain NaN/inf (failed runs); drop their base rows first")
    with np.errstate(invalid="ignore", divide="ignore"):
        S1, ST = _estimate(fA, fB, fAB)
        out = {"S1": S1, "ST": ST, "var": np.var(np.concatenate([fA, fB]), axis=0)}
        if bootstrap:
            rng = np.random.default_rng(seed)
            idx = rng.integers(0, n, size=(bootstrap, n))
            boot = [_estimate(fA[i], fB[i], fAB[:, i]) for i in idx]
            b1 = np.stack([b[0] for b in boot])
            bT = np.stack([b[1] for b in boot])
            lo, hi = 50 * (1 - confidence), 50 * (1 + confidence)
            for name, b in (("S1", b1), ("ST", bT)):
                out[f"{name}_lo"] = np.nanpercentile(b, lo, axis=0)
                out[f"{name}_hi"] = np.nanpercentile(b, hi, axis=0)
                out[f"{name}_se"] = np.nanstd(b, axis=0)
    return out


def complete_rows(ok, n, d):
    """Base rows ``j`` whose runs succeeded in every block (``ok``: (n (d+2),) booleans)."""
    ok = np.asarray(ok, dtype=bool)
    okA, okB, okAB = _split(ok, n, d)
    return okA & okB & np.all(okAB, axis=0)


def restrict(y, rows, n, d):
    """Outputs of a Saltelli design restricted to the base rows ``rows`` (a boolean (n,)
    mask): a Saltelli design of ``rows.sum()`` rows."""
    fA, fB, fAB = _split(y, n, d)
    return np.concatenate([fA[rows], fB[rows], fAB[:, rows].reshape(-1, *fA.shape[1:])])


def ishigami(x, a=7.0, b=0.1):
    """The Ishigami function on ``[-pi, pi]^3`` (a standard test of Sobol estimators)."""
    x = np.asarray(x, dtype=float)
    return np.sin(x[..., 0]) + a * np.sin(x[..., 1]) ** 2 + b * x[..., 2] ** 4 * np.sin(x[..., 0])


def ishigami_indices(a=7.0, b=0.1):
    """Closed-form first-order and total indices of :func:`ishigami`."""
    pi = np.pi
    V1 = 0.5 * (1 + b * pi**4 / 5) ** 2
    V2 = a**2 / 8
    V13 = b**2 * pi**8 * (1 / 18 - 1 / 50)
    V = V1 + V2 + V13
    S1 = np.array([V1, V2, 0.0]) / V
    ST = np.array([V1 + V13, V2, V13]) / V
    return S1, ST
