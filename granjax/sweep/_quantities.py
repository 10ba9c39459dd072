"""Quantities of interest: named, composable reductions of a trajectory.

A quantity is a JAX function ``f(traj, run) -> scalar`` of a :class:`~granjax.Trajectory`
and the :class:`Run` that produced it (law, parameters, program, initial state), so it
can be vmapped over a batch and differentiated. Reductions use only the valid points;
``stage=k`` restricts one to the points of stage ``k``.

A quantity that a run does not define (a strain level the program never reaches) is
NaN, and the sweep report counts those NaN with their reason; it is never mixed into
indices silently.

Built in (:data:`QUANTITIES`; ``name(key=value, ...)`` in configs):

``peak_eta``, ``eps1_at_peak_eta``, ``peak_q``, ``eps1_at_peak_q``
    the maximum of ``eta`` (``q``) and the axial strain where it occurs;
``epsv_at(eps1=0.05)``
    ``eps_v`` interpolated linearly at an axial strain level;
``at(column=..., where=..., value=...)``
    any column at a level of any monotone column;
``dilatancy_origin(stage=0)``
    ``-deps_v/deps1`` at the start of a stage, from the exact tangent response;
``K0(stage=-1)``
    ``s3/s1`` at the end of a stage (oedometric K0);
``undrained_strength``
    ``s_u = max q / 2``;
``p_phase_transformation``
    ``p`` at the minimum of ``p`` (where an undrained path turns from contraction to
    dilation);
``critical_state_p``
    ``p`` at the end of the program (the critical state when the program reaches it);
``final(column=...)``, ``max(column=...)``, ``min(column=...)``
    any column.

Your own: a function ``f(traj, run)``, passed as ``{"label": f}`` in Python or as
``"module:attribute"`` in a config.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, Callable

import equinox as eqx
import jax.numpy as jnp

from ..driver import response
from ..laws import resolve_reference


class Run(eqx.Module):
    """What produced a trajectory: ``law, params, program, state0``."""

    law: Any
    params: dict
    program: Any
    state0: Any


def _points(traj, stage):
    valid = traj.valid
    if stage is not None:
        k = stage if stage >= 0 else traj.status.shape[-1] + stage
        valid = valid & (traj.stage == k)
    return valid


def _arg(values, valid, best):
    masked = jnp.where(valid, values, -jnp.inf if best == "max" else jnp.inf)
    return jnp.argmax(masked) if best == "max" else jnp.argmin(masked)


def column_max(traj, run, column, stage=None):
    v = traj.column(column)
    return v[_arg(v, _points(traj, stage), "max")]


def column_min(traj, run, column, stage=None):
    v = traj.column(column)
    return v[_arg(v, _points(traj, stage), "min")]


def column_at_extremum(traj, run, column, of, best="max", stage=None):
    """``column`` where ``of`` is extreme (e.g. ``eps1`` at the peak of ``eta``)."""
    return traj.column(column)[_arg(traj.column(of), _points(traj, stage), best)]


def final(traj, run, column, stage=None):
    valid = _points(traj, stage)
    idx = jnp.max(jnp.where(valid, jnp.arange(valid.shape[-1]), -1))
    return traj.column(column)[idx]


def at(traj, run, column, where, value, stage=None):
    """``column`` interpolated linearly where the (monotone) ``where`` column first
    reaches ``value``; NaN if it never does."""
    valid = _points(traj, stage)
    x = traj.column(where)
    y = traj.column(column)
    idx = jnp.arange(x.shape[-1])
    x0 = x[jnp.argmax(valid)]
    up = value >= x0
    reached = valid & jnp.where(up, x >= value, x <= value)
    i = jnp.argmax(reached)
    j = jnp.max(jnp.where(valid & (idx < i), idx, -1))
    j = jnp.where(j < 0, i, j)
    dx = x[i] - x[j]
    w = jnp.where(dx == 0, 1.0, (value - x[j]) / jnp.where(dx == 0, 1.0, dx))
    out = y[j] + w * (y[i] - y[j])
    return jnp.where(jnp.any(reached), out, jnp.nan)


def dilatancy_origin(traj, run, stage=0):
    """``-deps_v/deps1`` of the exact tangent response at the first point of ``stage``."""
    valid = _points(traj, stage)
    i = jnp.argmax(valid)
    k = stage if stage >= 0 else len(run.program.stages) + stage
    x = None if traj.x is None else traj.x[i]
    if x is not None and getattr(x, "size", 1) == 0:
        x = None
    _, deps, _, _ = response(run.law, run.params, run.program.stages[k], traj.sigma[i], traj.v[i], x)
    return -jnp.sum(deps) / deps[0]


def K0(traj, run, stage=-1):
    return final(traj, run, "sig3", stage) / final(traj, run, "sig1", stage)


def undrained_strength(traj, run, stage=None):
    return 0.5 * column_max(traj, run, "q", stage)


def p_phase_transformation(traj, run, stage=None):
    return column_min(traj, run, "p", stage)


def critical_state_p(traj, run, stage=None):
    return final(traj, run, "p", stage)


QUANTITIES: dict[str, Callable] = {
    "peak_eta": lambda t, r, stage=None: column_max(t, r, "eta", stage),
    "eps1_at_peak_eta": lambda t, r, stage=None: column_at_extremum(t, r, "eps1", "eta", "max", stage),
    "peak_q": lambda t, r, stage=None: column_max(t, r, "q", stage),
    "eps1_at_peak_q": lambda t, r, stage=None: column_at_extremum(t, r, "eps1", "q", "max", stage),
    "epsv_at": lambda t, r, eps1, stage=None: at(t, r, "epsv", "eps1", eps1, stage),
    "at": at,
    "dilatancy_origin": dilatancy_origin,
    "K0": K0,
    "undrained_strength": undrained_strength,
    "p_phase_transformation": p_phase_transformation,
    "critical_state_p": critical_state_p,
    "final": final,
    "max": column_max,
    "min": column_min,
}


@dataclass(frozen=True)
class Quantity:
    """A labelled quantity: ``fn(traj, run, **kwargs)``.

    Static in a :class:`~granjax.Sweep`, so it hashes and compares by label, function and
    arguments together: two quantities of one label but different functions never share
    a compiled program."""

    label: str
    fn: Callable
    kwargs: tuple = ()

    def __call__(self, traj, run):
        return jnp.asarray(self.fn(traj, run, **dict(self.kwargs)), dtype=float)


_CALL = re.compile(r"^\s*([^\s(]+)\s*(?:\((.*)\))?\s*$")


def _value(text, where):
    text = text.strip()
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        return text[1:-1]
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"{where}: {text!r} is not a number or a quoted string") from None


def parse_quantity(spec, where="sweep.quantities") -> Quantity:
    """``"peak_eta"``, ``"epsv_at(eps1=0.05)"``, ``"at(column='q', where='eps1', value=0.1)"``
    or ``"module:function"``; a callable is taken as it is (labelled by its name)."""
    if isinstance(spec, Quantity):
        return spec
    if callable(spec):
        return Quantity(getattr(spec, "__name__", "quantity"), spec)
    if not isinstance(spec, str):
        raise ValueError(f"{where}: expected a quantity name like 'peak_eta', got {spec!r}")
    m = _CALL.match(spec)
    if not m:
        raise ValueError(f"{where}: cannot parse {spec!r}; expected name or name(key=value, ...)")
    name, args = m.group(1), m.group(2)
    kwargs = {}
    if args and args.strip():
        for part in args.split(","):
            key, eq, val = part.partition("=")
            if not eq or not key.strip().isidentifier():
                raise ValueError(f"{where}: {spec!r}: arguments must be key=value")
            kwargs[key.strip()] = _value(val, f"{where}: {spec!r}")
    if ":" in name:
        fn = resolve_reference(name, where)
        if not callable(fn):
            raise ValueError(f"{where}: {name!r} is not callable")
    elif name in QUANTITIES:
        fn = QUANTITIES[name]
    else:
        raise ValueError(f"{where}: unknown quantity {name!r}; built in: {', '.join(QUANTITIES)} "
                         f"(or 'module:function')")
    label = name.split(":")[-1] + ("" if not kwargs else "(" + ",".join(f"{k}={v}" for k, v in kwargs.items()) + ")")
    return Quantity(label, fn, tuple(sorted(kwargs.items())))
