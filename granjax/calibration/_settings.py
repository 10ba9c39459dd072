"""How a fit searches: :class:`FitSettings`, one frozen object, checked once when made.

A recipe's ``[fit]`` and ``[weights]`` tables become one (:mod:`._recipe`); in Python,
``granjax.fit(law, tests, FitSettings(free=("M",), n_points=30))`` or, for a few fields,
``granjax.fit(law, tests, free=("M",), n_points=30)``: the same object either way.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from ._kinds import COMPARED_QUANTITIES, KINDS
from ._uncertainty import UNCERTAINTY_METHODS

#: The fit's search methods: Levenberg-Marquardt on the exact Jacobian, or Adam on the
#: exact gradient followed by a few Levenberg-Marquardt steps.
METHODS = ("lm", "adam")

#: The weight tables and the keys each allows (``None``: any test id).
WEIGHT_KEYS = {"test_weights": None, "quantity_weights": COMPARED_QUANTITIES, "kind_weights": KINDS}


def _positive_int(name, value, least):
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise ValueError(f"{name} = {value!r}: expected an integer >= {least}")
    return value


def _weights(name, table):
    allowed = WEIGHT_KEYS[name]
    if not isinstance(table, dict):
        raise ValueError(f"{name} = {table!r}: expected a table of weights")
    out = {}
    for k, w in table.items():
        if allowed is not None and k not in allowed:
            raise ValueError(f"{name}.{k}: unknown key (allowed: {', '.join(allowed)})")
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not (0 <= w < math.inf):
            raise ValueError(f"{name}.{k} = {w!r}: expected a finite number >= 0")
        out[str(k)] = float(w)
    return out


@dataclass(frozen=True)
class FitSettings:
    """How :func:`granjax.fit` searches and weighs; every field checked when made.

    Attributes:
        free: the parameters fitted (``None``: the law's default free set).
        bounds: ``{name: (lo, hi)}`` over the law's own fit bounds.
        method: ``"lm"`` or ``"adam"`` (:data:`METHODS`).
        starts: starts of the search; the first at the start values, the others
            scattered around them in the fit's unbounded coordinates.
        seed: the scattered starts' random seed.
        n_points: sampled points per test.
        max_iter: the optimiser's step limit (Adam takes five times as many).
        test_weights: ``{test id: weight}`` (1 where not given).
        quantity_weights: ``{quantity: weight}``, quantities of :data:`COMPARED_QUANTITIES`.
        kind_weights: ``{kind: weight}``, kinds of :data:`KINDS` (a joint fit's balance).
        uncertainty: ``"none"``, ``"laplace"`` (the Gaussian at the optimum) or ``"nuts"``
            (the posterior sampled by NUTS, :mod:`granjax.calibration._nuts`): its samples'
            bands on every fitted and predicted test and their coverage
            (:mod:`granjax.calibration._uncertainty`).
        samples: the posterior samples run over the tests for the bands.
        chains: NUTS's chains (one vmapped program).
        warmup: NUTS's adaptation steps per chain.
        draws: NUTS's draws after the warm-up, over all chains.
        seconds: NUTS's time budget (None: none): the warm-up stops where it has used
            half of it, the draws where all of it is used (after two chunks of draws at
            least); the report says how many it took.
    """

    free: tuple[str, ...] | None = None
    bounds: dict = field(default_factory=dict)
    method: str = "lm"
    starts: int = 1
    seed: int = 0
    n_points: int = 40
    max_iter: int = 60
    test_weights: dict = field(default_factory=dict)
    quantity_weights: dict = field(default_factory=dict)
    kind_weights: dict = field(default_factory=dict)
    uncertainty: str = "none"
    samples: int = 200
    chains: int = 4
    warmup: int = 100
    draws: int = 1000
    seconds: float | None = None

    def __post_init__(self):
        put = object.__setattr__  # the checked, normalised values of a frozen object
        if self.free is not None:
            free = (self.free,) if isinstance(self.free, str) else self.free
            if not all(isinstance(k, str) for k in free):
                raise ValueError(f"free = {self.free!r}: expected parameter names")
            put(self, "free", tuple(free))
        if not isinstance(self.bounds, dict):
            raise ValueError(f"bounds = {self.bounds!r}: expected {{name: (lo, hi)}}")
        bounds = {}
        for k, b in self.bounds.items():
            ok = isinstance(b, (list, tuple)) and len(b) == 2 and all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in b)
            if not ok or not b[0] < b[1]:
                raise ValueError(f"bounds.{k} = {b!r}: expected [lo, hi] with lo < hi")
            bounds[k] = (float(b[0]), float(b[1]))
        put(self, "bounds", bounds)
        if self.method not in METHODS:
            raise ValueError(f"method = {self.method!r}: use {' or '.join(repr(m) for m in METHODS)}")
        _positive_int("starts", self.starts, 1)
        _positive_int("seed", self.seed, 0)
        _positive_int("n_points", self.n_points, 2)
        _positive_int("max_iter", self.max_iter, 1)
        if self.uncertainty not in UNCERTAINTY_METHODS:
            raise ValueError(f"uncertainty = {self.uncertainty!r}: use {' or '.join(map(repr, UNCERTAINTY_METHODS))}")
        _positive_int("samples", self.samples, 20)
        _positive_int("chains", self.chains, 2)
        _positive_int("warmup", self.warmup, 10)
        _positive_int("draws", self.draws, 2 * self.chains)
        if self.seconds is not None:
            ok = isinstance(self.seconds, (int, float)) and not isinstance(self.seconds, bool) and self.seconds > 0
            if not ok or self.seconds != self.seconds or self.seconds == float("inf"):
                raise ValueError(f"seconds = {self.seconds!r}: expected a positive number of seconds (or none)")
            put(self, "seconds", float(self.seconds))
        for name in WEIGHT_KEYS:
            put(self, name, _weights(name, getattr(self, name)))

    def replace(self, **changes) -> FitSettings:
        """These settings with ``changes`` (field names of this class), checked again."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise TypeError(f"FitSettings has no field(s) {', '.join(sorted(unknown))} "
                            f"(fields: {', '.join(f.name for f in dataclasses.fields(self))})")
        return dataclasses.replace(self, **changes)

    def as_json(self) -> dict:
        """The settings as ``fit.json`` stores them (lists for tuples)."""
        doc = dataclasses.asdict(self)
        doc["free"] = None if self.free is None else list(self.free)
        doc["bounds"] = {k: list(v) for k, v in self.bounds.items()}
        return doc


def settings_from(settings: FitSettings | None, changes: dict) -> FitSettings:
    """``settings`` (default: :class:`FitSettings`'s defaults) with the keyword ``changes``
    a call gave beside it."""
    base = FitSettings() if settings is None else settings
    if not isinstance(base, FitSettings):
        raise TypeError(f"settings = {settings!r}: expected a FitSettings")
    return base.replace(**changes) if changes else base
