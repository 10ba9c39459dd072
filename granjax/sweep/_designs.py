"""Sampling designs for sensitivity studies: grids, Latin hypercube, Sobol, Saltelli.

A design is built on the unit cube and mapped to each variable through its
distribution's inverse CDF (:class:`Variable`). Every design is deterministic given its
``seed``; the Sobol sequence is scipy's scrambled one (``scipy.stats.qmc``, which jax
already requires).

The Saltelli design for ``d`` variables and ``n`` base samples stacks the blocks
``A, B, AB_1, ..., AB_d`` (``n`` rows each; ``AB_i`` is ``A`` with column ``i`` taken
from ``B``), ``n (d + 2)`` runs in all, in that order (SALib's ordering is different:
it interleaves by base row).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

DISTRIBUTIONS = ("uniform", "loguniform", "normal", "lognormal")


@dataclass(frozen=True)
class Variable:
    """One swept input: ``name`` (``"M"``, ``"initial.e"``, ``"stages.0.until"``...),
    ``dist`` and its two numbers ``a, b``: ``(low, high)`` for ``uniform`` and
    ``loguniform``, ``(mean, std)`` for ``normal``, ``(mean, std)`` of ``ln x`` for
    ``lognormal``. ``nominal``: the point of local sensitivities (default: the median)."""

    name: str
    dist: str
    a: float
    b: float
    nominal: float | None = None

    def __post_init__(self):
        where = f"sweep.variables.{self.name}"
        if self.dist not in DISTRIBUTIONS:
            raise ValueError(f"{where}: dist = {self.dist!r}; use one of {', '.join(DISTRIBUTIONS)}")
        for key, val in (("a", self.a), ("b", self.b)):
            if not np.isfinite(val):
                raise ValueError(f"{where}: {key} = {val!r} must be finite")
        if self.dist in ("uniform", "loguniform") and not self.b > self.a:
            raise ValueError(f"{where}: high = {self.b} must be > low = {self.a}")
        if self.dist == "loguniform" and not self.a > 0:
            raise ValueError(f"{where}: loguniform needs low > 0, got {self.a}")
        if self.dist in ("normal", "lognormal") and not self.b > 0:
            raise ValueError(f"{where}: std = {self.b} must be > 0")

    def from_unit(self, u):
        """Inverse CDF: unit-cube coordinates ``u`` in (0, 1) to values."""
        u = np.asarray(u, dtype=float)
        if self.dist == "uniform":
            return self.a + u * (self.b - self.a)
        if self.dist == "loguniform":
            x = np.exp(np.log(self.a) + u * (np.log(self.b) - np.log(self.a)))
            return np.where(u == 0.0, self.a, np.where(u == 1.0, self.b, x))  # exact bounds
        from scipy.special import ndtri  # imported on use (scipy.stats costs a second at import)

        z = ndtri(np.clip(u, 1e-12, 1 - 1e-12))
        return self.a + self.b * z if self.dist == "normal" else np.exp(self.a + self.b * z)

    @property
    def center(self) -> float:
        return float(self.from_unit(0.5)) if self.nominal is None else float(self.nominal)

    @property
    def range(self) -> tuple[float, float]:
        """The bounds (uniform laws) or the 5 % and 95 % quantiles (normal laws): the
        low/high points of a tornado plot."""
        if self.dist in ("uniform", "loguniform"):
            return float(self.from_unit(0.0)), float(self.from_unit(1.0))
        return float(self.from_unit(0.05)), float(self.from_unit(0.95))


@dataclass(frozen=True)
class Design:
    """Sample values ``x`` (runs, d) in the order of ``variables``; ``kind``;
    ``n_base`` (Saltelli: rows per block)."""

    variables: tuple[Variable, ...]
    x: np.ndarray
    kind: str
    n_base: int

    @property
    def names(self):
        return tuple(v.name for v in self.variables)

    def __len__(self):
        return self.x.shape[0]


def _map(variables, u):
    return np.stack([v.from_unit(u[:, i]) for i, v in enumerate(variables)], axis=1)


def grid(variables, levels) -> Design:
    """Full factorial: ``levels`` points per variable (an int, or one per variable) at the
    bounds and evenly between them (quantiles ``(k + 1/2)/levels`` for normal laws)."""
    variables = tuple(variables)
    levels = [levels] * len(variables) if np.ndim(levels) == 0 else list(levels)
    if len(levels) != len(variables) or any(int(k) < 1 for k in levels):
        raise ValueError(f"sweep.n (grid levels) = {levels}: one positive level count per variable")
    axes = []
    for v, k in zip(variables, levels):
        k = int(k)
        if v.dist in ("uniform", "loguniform"):
            u = np.linspace(0.0, 1.0, k) if k > 1 else np.array([0.5])
        else:
            u = (np.arange(k) + 0.5) / k
        axes.append(v.from_unit(u))
    x = np.array(list(itertools.product(*axes)), dtype=float).reshape(-1, len(variables))
    return Design(variables, x, "grid", x.shape[0])


def latin_hypercube(variables, n, seed=0) -> Design:
    """``n`` samples, one in each of ``n`` equal-probability strata of every variable."""
    variables = tuple(variables)
    rng = np.random.default_rng(seed)
    d = len(variables)
    u = (np.argsort(rng.random((n, d)), axis=0) + rng.random((n, d))) / n
    return Design(variables, _map(variables, u), "lhs", n)


def random(variables, n, seed=0) -> Design:
    """Plain Monte Carlo."""
    variables = tuple(variables)
    u = np.random.default_rng(seed).random((n, len(variables)))
    return Design(variables, _map(variables, u), "random", n)


def _sobol_unit(d, n, seed):
    if n < 2 or n & (n - 1):
        raise ValueError(f"sweep.n = {n}: a Sobol design needs a power of two")
    from scipy.stats import qmc

    return qmc.Sobol(d, scramble=True, seed=seed).random(n)


def sobol(variables, n, seed=0) -> Design:
    """``n`` (a power of two) points of a scrambled Sobol sequence."""
    variables = tuple(variables)
    return Design(variables, _map(variables, _sobol_unit(len(variables), n, seed)), "sobol", n)


def saltelli(variables, n, seed=0) -> Design:
    """Saltelli's design for first-order and total Sobol indices: blocks ``A, B,
    AB_1..AB_d`` of ``n`` rows, from a ``2d``-dimensional Sobol sequence."""
    variables = tuple(variables)
    d = len(variables)
    u = _sobol_unit(2 * d, n, seed)
    A, B = u[:, :d], u[:, d:]
    blocks = [A, B]
    for i in range(d):
        AB = A.copy()
        AB[:, i] = B[:, i]
        blocks.append(AB)
    return Design(variables, _map(variables, np.concatenate(blocks)), "saltelli", n)


DESIGNS = {"grid": grid, "lhs": latin_hypercube, "random": random, "sobol": sobol, "saltelli": saltelli}


def make_design(kind, variables, n, seed=0) -> Design:
    if kind not in DESIGNS:
        raise ValueError(f"sweep.design = {kind!r}; use one of {', '.join(DESIGNS)}")
    if kind == "grid":
        return grid(variables, n)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"sweep.n = {n!r}: expected a positive integer")
    return DESIGNS[kind](variables, int(n), seed)
