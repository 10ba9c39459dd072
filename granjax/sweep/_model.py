"""The model of a sweep: one simulation per design row, reduced to quantities of interest.

Variable names: a law parameter (``"M"``, or ``"params.M"``), ``"initial.p"``,
``"initial.e"``, ``"initial.v"``, ``"initial.OCR"``, ``"initial.p_c"``, or a program
value ``"stages.K.until"`` (the stop value of stage ``K``) and ``"stages.K.rate"`` (its
driving rate; a rows stage's rates are scaled together).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from .._state import as_leaves
from .._status import Status
from ..driver import Options, initial_state, integrate, prepare
from ._quantities import Run, parse_quantity


_INITIAL = ("p", "e", "v", "OCR", "p_c")


class Sweep(eqx.Module):
    """One simulation per design row, reduced to quantities of interest.

    ``law, params`` (base values), ``program`` (base program), ``initial`` (base
    initial-state numbers: ``p`` or ``sigma``, ``e``/``v`` or ``OCR``/``p_c``),
    ``names`` (the design's variables, static), ``quantities`` (static), ``options``.
    """

    law: object
    params: dict
    program: object
    initial: dict
    names: tuple = eqx.field(static=True)
    quantities: tuple = eqx.field(static=True)
    options: Options = Options(rtol=1e-6, atol=1e-8)

    def __check_init__(self):
        known = set(self.law.parameter_names())
        for name in self.names:
            kind, key = _target(name)
            if kind == "param" and key not in known:
                raise ValueError(f"sweep.variables.{name}: not a parameter of law {self.law.name!r} "
                                 f"({', '.join(sorted(known))}), nor initial.* / stages.K.until / stages.K.rate")
            if kind == "initial" and key not in _INITIAL:
                raise ValueError(f"sweep.variables.{name}: initial.{key} cannot be swept (use one of "
                                 f"{', '.join('initial.' + k for k in _INITIAL)})")
            if kind == "initial" and key == "p" and "p" not in self.initial:
                raise ValueError(f"sweep.variables.{name}: the base initial state gives sigma, not p")
            if kind == "stage":
                k, what = key
                if not 0 <= k < len(self.program.stages):
                    raise ValueError(f"sweep.variables.{name}: the program has {len(self.program.stages)} stage(s)")
                if what not in ("until", "rate"):
                    raise ValueError(f"sweep.variables.{name}: use stages.{k}.until or stages.{k}.rate")
        if not self.quantities:
            raise ValueError("sweep.quantities: give at least one quantity")

    @property
    def labels(self):
        return tuple(q.label for q in self.quantities)

    def build(self, x):
        """``(params, state0, program)`` of design row ``x`` (in the order of ``names``)."""
        params = dict(self.params)
        initial = dict(self.initial)
        program = self.program
        for i, name in enumerate(self.names):
            kind, key = _target(name)
            if kind == "param":
                params[key] = x[i]
            elif kind == "initial":
                initial[key] = x[i]
                if key in ("e", "v"):
                    initial.pop("v" if key == "e" else "e", None)
                    initial.pop("OCR", None), initial.pop("p_c", None)
                if key in ("OCR", "p_c"):
                    for other in ("e", "v", "OCR", "p_c"):
                        if other != key:
                            initial.pop(other, None)
            else:
                k, what = key
                if what == "until":
                    program = eqx.tree_at(lambda p: p.stages[k].until.value, program, x[i])
                else:
                    b0 = program.stages[k].b
                    ref = b0[jnp.argmax(jnp.abs(b0))]
                    program = eqx.tree_at(lambda p: p.stages[k].b, program, b0 * (x[i] / ref))
        return params, _state(self.law, params, initial), program

    def trajectory(self, x):
        params, state0, program = self.build(x)
        return integrate(self.law, params, program, state0, self.options)

    def evaluate(self, x):
        """``(quantities (k,), status)`` of design row ``x``: ``status`` is 0 when every
        stage met its stop condition, else the first failing stage's code
        (``granjax.Status``)."""
        params, state0, program = self.build(x)
        traj = integrate(self.law, params, program, state0, self.options)
        run = Run(self.law, params, program, state0)
        qs = jnp.stack([q(traj, run) for q in self.quantities])
        bad = traj.status != Status.OK.code
        status = jnp.where(jnp.any(bad), traj.status[jnp.argmax(bad)], Status.OK.code)
        return qs, status

    def check(self, x):
        """Concrete checks of one design row (named errors before anything is traced)."""
        params, state0, program = self.build(jnp.asarray(x, dtype=float))
        prepare(self.law, params, program, state0, self.options)


def make_sweep(law, params, program, initial, names, quantities, options=None) -> Sweep:
    """A :class:`Sweep` with every number made an array leaf (so new values never
    recompile) and quantities parsed (:func:`granjax.sweep._quantities.parse_quantity`)."""
    as_leaf = lambda v: jnp.asarray(v, dtype=float)  # noqa: E731
    quantities = tuple(parse_quantity(q) for q in quantities)
    labels = [q.label for q in quantities]
    dup = sorted({lab for lab in labels if labels.count(lab) > 1})
    if dup:
        raise ValueError(f"sweep.quantities: duplicate label(s) {', '.join(dup)}")
    return Sweep(law=law, params={k: as_leaf(v) for k, v in params.items()}, program=program,
                 initial={k: as_leaf(v) for k, v in initial.items()}, names=tuple(names),
                 quantities=quantities,
                 options=as_leaves(Options(rtol=1e-6, atol=1e-8) if options is None else options))


def _target(name):
    parts = name.split(".")
    if parts[0] == "initial" and len(parts) == 2:
        return "initial", parts[1]
    if parts[0] == "stages" and len(parts) == 3 and parts[1].isdigit():
        return "stage", (int(parts[1]), parts[2])
    if parts[0] == "params" and len(parts) == 2:
        return "param", parts[1]
    if len(parts) == 1:
        return "param", name
    raise ValueError(f"sweep.variables.{name}: expected a parameter, initial.<key> or stages.<K>.<until|rate>")


def _state(law, params, initial):
    if "OCR" in initial or "p_c" in initial:
        if not hasattr(law, "initial_state"):
            raise ValueError(f"initial: OCR / p_c need a law with a yield surface (Cam-clay), not {law.name!r}")
        kw = {"OCR": initial["OCR"]} if "OCR" in initial else {"p_c": initial["p_c"]}
        return law.initial_state(params, p=initial["p"], **kw)
    return initial_state(p=initial.get("p"), sigma=initial.get("sigma"), e=initial.get("e"), v=initial.get("v"))


# --- batched, chunked, sharded evaluation ---------------------------------------------------------


#: ``(sweep, xs) -> (qs, status)`` over a batch: vmapped and jitted (one compilation per
