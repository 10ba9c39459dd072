"""Loading programs: stages of three mixed-control rows.

A stage imposes three linear rows on the increments (Niemunis' ``*ObeyRestrictions``)

    S @ dsig + E @ deps = b(t) dt

and a stop condition on any output quantity (``"eps1 >= 0.2"``, ``"q >= 300"``,
``"p <= 5"``...), located exactly by a diffrax event. A program is a sequence of
stages; each starts from the state the previous one reached. The driving rate of a
preset is the right-hand side of its driving row, per unit ``t``; its sign sets the
direction.

Each preset is three documented rows. Stage arrays (rows, rates, stop value, ``t_max``)
are pytree leaves: they can be vmapped over and differentiated; names and options are
static.
"""

from __future__ import annotations

import re

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._jit import per_instance
from .._state import array_module
from ._names import STATE_QUANTITIES

BRANCHES = ("characteristic", "through")
PRESETS = (
    "isotropic", "drained_triaxial", "drained_extension", "constant_p", "undrained",
    "oedometric", "proportional", "true_triaxial", "rows",
)

_COND = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*(>=|<=)\s*([-+0-9.eE]+)\s*$")


class Condition(eqx.Module):
    """``quantity op value`` with ``op`` in ``>=``, ``<=``; ``value`` is a leaf."""

    quantity: str = eqx.field(static=True)
    op: str = eqx.field(static=True)
    value: jnp.ndarray

    def __check_init__(self):
        if self.quantity not in STATE_QUANTITIES:
            raise ValueError(
                f"until: unknown quantity {self.quantity!r}; use one of {', '.join(STATE_QUANTITIES)}"
            )
        if self.op not in (">=", "<="):
            raise ValueError(f"until: operator must be '>=' or '<=', got {self.op!r}")

    def residual(self, value):
        """Negative before the condition holds, zero where it is met, positive after."""
        return value - self.value if self.op == ">=" else self.value - value

    def __str__(self):
        return f"{self.quantity} {self.op} {float(self.value):g}"

    def leaves(self) -> "Stop":
        """The same condition with quantity and operator as array leaves."""
        return Stop(index=np.asarray(STATE_QUANTITIES.index(self.quantity)),
                    sign=np.asarray(1.0 if self.op == ">=" else -1.0), value=self.value)


class Stop(eqx.Module):
    """A stop condition made of leaves only (the driver's form of a :class:`Condition`):
    ``residual = sign * (quantities[index] - value)`` over the quantities in the order of
    ``STATE_QUANTITIES``. ``eps1 >= 0.2`` and ``q <= 300`` share one compiled program."""

    index: jnp.ndarray
    sign: jnp.ndarray
    value: jnp.ndarray

    def leaves(self) -> "Stop":
        return self

    def residual_of(self, quantities):
        """Residual from the vector of every quantity (``STATE_QUANTITIES`` order).

        The quantity is picked by a mask, not by indexing: under ``vmap`` over the
        initial state, ``quantities[index]`` became a gather that sent XLA's algebraic
        simplifier into a circular loop (a dozen error lines per compile of a sweep)."""
        pick = jnp.arange(quantities.shape[0]) == self.index
        return self.sign * (jnp.sum(jnp.where(pick, quantities, 0.0)) - self.value)


def parse_condition(text) -> Condition:
    """Parse ``"eps1 >= 0.2"`` into a :class:`Condition` (clear error on bad text)."""
    if isinstance(text, Condition):
        return text
    if not isinstance(text, str):
        raise ValueError(f"until: expected a string like 'eps1 >= 0.2', got {text!r}")
    m = _COND.match(text)
    if not m:
        raise ValueError(f"until: cannot parse {text!r}; expected '<quantity> >= <number>' or '<= <number>'")
    quantity, op, value = m.groups()
    try:
        num = float(value)
    except ValueError as exc:  # pragma: no cover - the regex admits few bad numbers
        raise ValueError(f"until: {value!r} in {text!r} is not a number") from exc
    return Condition(quantity=quantity, op=op, value=np.asarray(num))


class Stage(eqx.Module):
    """One stage: rows ``S dsig + E deps = b(t)``, a stop condition and options.

    * ``S, E``: (3, 3); ``b``: (3,) constant rates, or a time table ``table_t`` (k,),
      ``table_b`` (k, 3) interpolated linearly in the stage's own time.
    * ``until``: the stop :class:`Condition`; ``t_max``: a stage-time limit (failure if
      the condition is not met by then).
    * ``bifurcation``: ``None``, ``"characteristic"`` or ``"through"``. When set, the
      driver watches the mixed system for singularity (the undrained transcritical
      bifurcation); at it, ``"characteristic"`` replaces row ``bif_row`` by
      ``ds1 - r* ds3 = 0`` (follow the line ``s1/s3 = r*`` reached, ``q = M s3`` for
      Rowe) and ``"through"`` keeps the rows (carry on vertically).
    * ``drained``: ``False`` for undrained stages (the excess pore pressure ``-Δs3`` is
      reported); ``q_kind``: ``"axisymmetric"`` or ``"mises"`` (true triaxial output).
    """

    S: jnp.ndarray
    E: jnp.ndarray
    b: jnp.ndarray
    until: Condition
    t_max: jnp.ndarray
    table_t: jnp.ndarray | None = None
    table_b: jnp.ndarray | None = None
    bifurcation: str | None = eqx.field(static=True, default=None)
    bif_row: int = eqx.field(static=True, default=2)
    drained: bool = eqx.field(static=True, default=True)
    q_kind: str = eqx.field(static=True, default="axisymmetric")
    name: str = eqx.field(static=True, default="rows")
    row_labels: tuple = eqx.field(static=True, default=())

    def __check_init__(self):
        if jnp.shape(self.S) != (3, 3) or jnp.shape(self.E) != (3, 3):
            raise ValueError(f"stage {self.name!r}: S and E must be 3x3, got {jnp.shape(self.S)} and {jnp.shape(self.E)}")
        if jnp.shape(self.b) != (3,):
            raise ValueError(f"stage {self.name!r}: b must have 3 entries, got shape {jnp.shape(self.b)}")
        if self.bifurcation not in (None,) + BRANCHES:
            raise ValueError(
                f"stage {self.name!r}: branch = {self.bifurcation!r}; use 'characteristic' or 'through'"
            )
        if self.q_kind not in ("axisymmetric", "mises"):
            raise ValueError(f"stage {self.name!r}: q_kind = {self.q_kind!r}; use 'axisymmetric' or 'mises'")
        if (self.table_t is None) != (self.table_b is None):
            raise ValueError(f"stage {self.name!r}: a time table needs both table_t and table_b")

    def rate(self, tau):
        """Right-hand side ``b`` at stage time ``tau``."""
        if self.table_t is None:
            return self.b
        return jnp.stack(
            [jnp.interp(tau, self.table_t, self.table_b[:, i]) for i in range(3)]
        )

    def imposed(self, dsig, deps):
        """``S dsig + E deps`` (the left-hand side of the rows)."""
        return self.S @ dsig + self.E @ deps


_ROW_SIG = {  # helpers for readable presets
    "s1": (1.0, 0.0, 0.0), "s2": (0.0, 1.0, 0.0), "s3": (0.0, 0.0, 1.0),
    "p": (1 / 3, 1 / 3, 1 / 3), "s1-s2": (1.0, -1.0, 0.0), "s2-s3": (0.0, 1.0, -1.0),
}
_ZERO = (0.0, 0.0, 0.0)


def _f64(x):
    """A float64 array: NumPy for concrete values, jax for traced ones (``array_module``)."""
    return array_module(x).asarray(x, dtype=float)


def _default_t_max(rate):
    rate = abs(_f64(rate))
    return 1.0e6 / array_module(rate).where(rate > 0, rate, 1.0)


def _assemble(name, S, E, rate_row, rate, until, t_max, labels, **kw):
    """A preset stage: rows ``S, E``, the driving ``rate`` on row ``rate_row``."""
    rate = _f64(rate)
    b = array_module(rate).where(np.arange(3) == rate_row, rate, 0.0)
    t_max = _default_t_max(rate) if t_max is None else _f64(t_max)
    return Stage(S=_f64(S), E=_f64(E), b=b,
                 until=parse_condition(until), t_max=t_max, name=name, row_labels=labels, **kw)


def _make(name, rows, rate_row, rate, until, t_max, labels, **kw):
    """A preset from ``(S row, E row)`` pairs."""
    S = [r[0] for r in rows]
    E = [r[1] for r in rows]
    return _assemble(name, S, E, rate_row, rate, until, t_max, labels, **kw)


def _check_control(name, control, allowed):
    if control not in allowed:
        raise ValueError(f"stage {name!r}: control = {control!r}; use one of {', '.join(allowed)}")


def isotropic(rate, until, control="stress", t_max=None):
    """Isotropic compression (``rate`` > 0) or unloading (< 0)."""
    _check_control("isotropic", control, ("stress", "strain"))
    rows = [
        (_ROW_SIG["s1-s2"], _ZERO),             # ds1 - ds2 = 0
        (_ROW_SIG["s2-s3"], _ZERO),             # ds2 - ds3 = 0
        (_ROW_SIG["p"], _ZERO) if control == "stress" else (_ZERO, (1.0, 1.0, 1.0)),
        # dp = rate   |   depsv = rate
    ]
    labels = ("ds1 - ds2 = 0", "ds2 - ds3 = 0", "dp = rate" if control == "stress" else "depsv = rate")
    return _make("isotropic", rows, 2, rate, until, t_max, labels)


def _drained(name, sign, rate, until, control, t_max):
    _check_control(name, control, ("stress", "strain"))
    drive = "rate" if sign > 0 else "-rate"
    rows = [
        (_ROW_SIG["s2"], _ZERO),                # ds2 = 0
        (_ROW_SIG["s3"], _ZERO),                # ds3 = 0
        ((_ZERO, (1.0, 0.0, 0.0)) if control == "strain" else (_ROW_SIG["s1"], _ZERO)),
        # deps1 = (+/-) rate | ds1 = (+/-) rate
    ]
    labels = ("ds2 = 0", "ds3 = 0", f"deps1 = {drive}" if control == "strain" else f"ds1 = {drive}")
    return _make(name, rows, 2, sign * _f64(rate), until, t_max, labels)


def drained_triaxial(rate, until, control="strain", t_max=None):
    """Drained triaxial compression at constant cell pressure: ``deps1 = rate`` (or ``ds1``)."""
    return _drained("drained_triaxial", 1.0, rate, until, control, t_max)


def drained_extension(rate, until, control="strain", t_max=None):
    """Drained triaxial extension at constant cell pressure: ``rate`` > 0 extends.

    The driving row is ``deps1 = -rate`` (or ``ds1 = -rate``).
    """
    return _drained("drained_extension", -1.0, rate, until, control, t_max)


def constant_p(rate, until, t_max=None):
    """Compression at constant mean stress, strain-driven."""
    rows = [
        (_ROW_SIG["s2-s3"], _ZERO),             # ds2 - ds3 = 0
        (_ROW_SIG["p"], _ZERO),                 # dp = 0
        (_ZERO, (1.0, 0.0, 0.0)),               # deps1 = rate
    ]
    return _make("constant_p", rows, 2, rate, until, t_max, ("ds2 - ds3 = 0", "dp = 0", "deps1 = rate"))


def undrained(rate, until, branch="characteristic", t_max=None):
    """Undrained (constant volume) axisymmetric test, strain-driven.

    Rows ``deps1 = rate``, ``deps2 - deps3 = 0``, ``depsv = 0``; for the shipped
    (transversely isotropic) laws ``ds2 = ds3`` follows. At the transcritical
    bifurcation (``nu = 1/2``) the row ``depsv = 0`` becomes degenerate; the default
    ``branch="characteristic"`` replaces it by ``ds1 - r* ds3 = 0``.
    """
    if branch not in BRANCHES:
        raise ValueError(f"stage 'undrained': branch = {branch!r}; use 'characteristic' or 'through'")
    rows = [
        (_ZERO, (1.0, 0.0, 0.0)),               # deps1 = rate
        (_ZERO, (0.0, 1.0, -1.0)),              # deps2 - deps3 = 0
        (_ZERO, (1.0, 1.0, 1.0)),               # depsv = 0
    ]
    return _make("undrained", rows, 0, rate, until, t_max,
                 ("deps1 = rate", "deps2 - deps3 = 0", "depsv = 0"),
                 bifurcation=branch, bif_row=2, drained=False)


def oedometric(rate, until, control="stress", t_max=None):
    """Oedometric (1-D) compression ``eps2 = eps3 = 0``."""
    _check_control("oedometric", control, ("stress", "strain"))
    rows = [
        (_ZERO, (0.0, 1.0, 0.0)),               # deps2 = 0
        (_ZERO, (0.0, 0.0, 1.0)),               # deps3 = 0
        ((_ROW_SIG["s1"], _ZERO) if control == "stress" else (_ZERO, (1.0, 0.0, 0.0))),
        # ds1 = rate | deps1 = rate
    ]
    labels = ("deps2 = 0", "deps3 = 0", "ds1 = rate" if control == "stress" else "deps1 = rate")
    return _make("oedometric", rows, 2, rate, until, t_max, labels)


def proportional(k, rate, until, t_max=None):
    """Proportional stress path ``dq/dp = k``, driven by ``dp = rate``."""
    k = _f64(k)
    S = array_module(k).stack([
        np.array([0.0, 1.0, -1.0]),                              # ds2 - ds3 = 0
        np.array([1.0, 0.0, -1.0]) - k * np.full(3, 1.0 / 3.0),  # dq - k dp = 0
        np.full(3, 1.0 / 3.0),                                   # dp = rate
    ])
    return _assemble("proportional", S, np.zeros((3, 3)), 2, rate, until, t_max,
                     ("ds2 - ds3 = 0", "dq - k dp = 0", "dp = rate"))


def true_triaxial(b_lode, rate, until, t_max=None):
    """True triaxial at constant ``b = (s2 - s3)/(s1 - s3)`` and constant ``p``, driven by ``deps1``."""
    bl = _f64(b_lode)
    S = array_module(bl).stack([
        np.array([0.0, 1.0, -1.0]) - bl * np.array([1.0, 0.0, -1.0]),  # d(s2-s3) - b d(s1-s3) = 0
        np.full(3, 1.0 / 3.0),                                         # dp = 0
        np.zeros(3),                                                   # (strain row)
    ])
    E = np.zeros((3, 3))
    E[2, 0] = 1.0                                                      # deps1 = rate
    return _assemble("true_triaxial", S, E, 2, rate, until, t_max,
                     ("d(s2-s3) - b d(s1-s3) = 0", "dp = 0", "deps1 = rate"), q_kind="mises")


def rows(S, E, b, until, t_max=None, table_t=None, table_b=None, branch=None, bif_row=2,
         drained=True, q_kind="axisymmetric"):
    """Explicit rows ``S dsig + E deps = b`` (or a time table ``table_t``, ``table_b``)."""
    S = _f64(S)
    E = _f64(E)
    b = np.zeros(3) if b is None else _f64(b)
    if table_t is not None:
        table_t = _f64(table_t)
        table_b = _f64(table_b)
        if table_b.ndim != 2 or table_b.shape != (table_t.shape[0], 3):
            raise ValueError(
                f"stage 'rows': table_b must have shape ({table_t.shape[0]}, 3), got {table_b.shape}"
            )
        t_default = table_t[-1] if t_max is None else t_max
    else:
        t_default = _default_t_max(array_module(b).max(abs(b))) if t_max is None else t_max
    return Stage(S=S, E=E, b=b, until=parse_condition(until), t_max=_f64(t_default),
                 table_t=table_t, table_b=table_b, bifurcation=branch, bif_row=bif_row,
                 drained=drained, q_kind=q_kind, name="rows")


def structural(stage: Stage) -> Stage:
    """``stage`` with only what changes a compiled program's shape left static: names and
    row labels dropped, the stop condition as leaves (:class:`Stop`). Two presets with the
    same row structure (``drained_triaxial`` and ``drained_extension``, ``eps1 >=`` and
    ``q >=``) compile once."""
    if stage.name == "" and isinstance(stage.until, Stop):
        return stage
    return Stage(
        S=stage.S, E=stage.E, b=stage.b, until=stage.until.leaves(), t_max=stage.t_max,
        table_t=stage.table_t, table_b=stage.table_b, bifurcation=stage.bifurcation,
        bif_row=stage.bif_row, drained=stage.drained, q_kind=stage.q_kind, name="", row_labels=())


class Program(eqx.Module):
    """A sequence of stages, run one after the other from the state reached."""

    stages: tuple

    def __check_init__(self):
        if len(self.stages) == 0:
            raise ValueError("program: needs at least one stage")
        for i, s in enumerate(self.stages):
            if not isinstance(s, Stage):
                raise ValueError(f"program: stages[{i}] is {type(s).__name__}, not a Stage")

    def __len__(self):
        return len(self.stages)

    @per_instance
    def structural(self) -> "Program":
        """The program with every stage in :func:`structural` form (the jit key; built
        once per program object)."""
        return Program(stages=tuple(structural(s) for s in self.stages))


def program(*stages) -> Program:
    """``program(stage1, stage2, ...)`` or ``program([stages])``."""
    if len(stages) == 1 and isinstance(stages[0], (list, tuple)):
        stages = tuple(stages[0])
    return Program(stages=tuple(stages))
