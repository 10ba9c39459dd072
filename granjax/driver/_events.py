"""The root finder that locates a phase's events within the step that triggered one.

diffrax hands its event root finder one function of ``t`` for all of a phase's events
(stop, switch, bifurcation, domain, lost zone, time limit), a tuple with one entry per
event, in which every entry but the first triggered one is zero (diffrax keeps one
triggered event per step; with none triggered every entry is the distance to the step's
end). The sum of the entries is therefore the triggered event's own function, a scalar,
and the event time is its root in ``[t_prev, t_next]``, where it changes sign.

Newton's method (``optx.Newton``) linearises the whole tuple at every iterate, the
bifurcation's zone solve included, and JAX traced that derivative into every program
(``python -m benchmarks.programs`` counts the operations). A bracketing method needs only values.
Bisection took about 35 halvings from one step to ``event_tol``, each one evaluation of
the dense output and of the event functions: most of a short path's run (a drained path
to ``eps1 = 1e-7`` ran 2526 XLA kernels, 1042 with this finder). Regula falsi with
Anderson and Björck's scaling (:class:`EventRegulaFalsi`) keeps the bracket and converges
superlinearly: it finds a boolean event's root (the distance to the step's end, a line)
and the time limit's in one secant step. On the benchmark's paths (``python -m benchmarks``)
a stop condition takes 3 steps instead of 37-40 (the first evaluates the bracket's two
ends), and the undrained path's two events (the bifurcation, then the stop) 9 instead of
78. Where the secant point falls outside the bracket (ends of one sign), it bisects. Its
evaluations share one ``vmap`` over two times, so the program holds one copy of the event
functions (the bifurcation's zone solve among them) for the root finder instead of three.

The event time's derivative is unchanged: ``optx.root_find`` differentiates the root
implicitly (from the event function's derivative at the root), whatever finds it.
"""

from __future__ import annotations

from typing import Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx


class _State(eqx.Module):
    lower: jax.Array
    upper: jax.Array
    f_lower: jax.Array
    f_upper: jax.Array
    started: jax.Array  # the bracket's ends have been evaluated
    moved: jax.Array  # the end the last step replaced: -1 lower, +1 upper, 0 none
    found: jax.Array  # an evaluation was exactly zero: the root itself


def _scalar(fn, y, args):
    """The triggered event's value at ``y``: the sum of the tuple's entries."""
    out, aux = fn(y, args)
    return sum(jnp.asarray(a, dtype=float) for a in jax.tree_util.tree_leaves(out)), aux


def _secant_root(lower, upper, f_lower, f_upper):
    """The root of the line through the bracket's ends, and whether it exists."""
    df = f_upper - f_lower
    ok = df != 0
    return lower - f_lower * (upper - lower) / jnp.where(ok, df, 1.0), ok


def _secant(lower, upper, f_lower, f_upper):
    """The secant root of the bracket where it lies strictly inside, else the midpoint."""
    t, ok = _secant_root(lower, upper, f_lower, f_upper)
    inside = ok & (t > lower) & (t < upper)
    return jnp.where(inside, t, lower + 0.5 * (upper - lower))


class EventRegulaFalsi(optx.AbstractRootFinder):
    """Regula falsi on the triggered event's function over the step's bracket
    ``options["lower"], options["upper"]`` (which diffrax passes), until the bracket is
    narrower than ``atol + rtol |t|`` or an evaluation is zero, then one secant step
    across it. The side holding the root is found from the signs at the bracket's ends
    (no error check, so no host callback). When the same end is replaced twice in a row,
    the other end's value is scaled down (Anderson and Björck; halved in the Illinois
    rule), so both ends close in on the root.

    Every evaluation goes through one ``vmap`` over two times in :meth:`step`: the
    bracket's ends at the first step, the new point (twice) after it. So the program
    holds one copy of the event functions (the bifurcation's zone solve among them) for
    the root finder, not three."""

    rtol: Any
    atol: Any
    norm: ClassVar = jnp.abs

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        lower = jnp.asarray(options["lower"], dtype=float)
        upper = jnp.asarray(options["upper"], dtype=float)
        zero = jnp.zeros((), dtype=float)
        return _State(lower=lower, upper=upper, f_lower=zero, f_upper=zero, started=jnp.asarray(False),
                      moved=jnp.zeros((), dtype=jnp.int32), found=jnp.asarray(False))

    def step(self, fn, y, args, options, state, tags):
        new = _secant(state.lower, state.upper, state.f_lower, state.f_upper)
        at = jnp.where(state.started, jnp.stack([new, new]), jnp.stack([state.lower, state.upper]))
        values, aux = jax.vmap(lambda t: _scalar(fn, t, args))(at)
        aux = jax.tree_util.tree_map(lambda a: a[0], aux)
        value = values[0]
        zero = value == 0
        # the root lies on the side where the sign differs from the lower end's; a zero
        # is the root itself, kept as the upper end (which postprocess returns)
        left = (jnp.sign(value) != jnp.sign(state.f_lower)) | zero
        # Anderson-Bjorck: where the new point replaces the end the last step replaced,
        # the kept end's value is scaled by m = 1 - f_new / f_replaced (by 1/2 if m <= 0)
        f_out = jnp.where(left, state.f_upper, state.f_lower)
        m = 1.0 - value / jnp.where(f_out != 0, f_out, 1.0)
        m = jnp.where(m > 0, m, 0.5)
        f_lower = jnp.where(left & (state.moved == 1), m * state.f_lower, state.f_lower)
        f_upper = jnp.where(~left & (state.moved == -1), m * state.f_upper, state.f_upper)
        narrowed = _State(lower=jnp.where(left, state.lower, new), upper=jnp.where(left, new, state.upper),
                          f_lower=jnp.where(left, f_lower, value), f_upper=jnp.where(left, value, f_upper),
                          started=jnp.asarray(True), moved=jnp.where(left, 1, -1).astype(jnp.int32), found=zero)
        ends = _State(lower=state.lower, upper=state.upper, f_lower=values[0], f_upper=values[1],
                      started=jnp.asarray(True), moved=jnp.zeros((), dtype=jnp.int32), found=values[1] == 0)
        out = jax.tree_util.tree_map(lambda a, b: jnp.where(state.started, a, b), narrowed, ends)
        return out.upper, out, aux

    def terminate(self, fn, y, args, options, state, tags):
        small = jnp.abs(state.upper - state.lower) < self.atol + self.rtol * jnp.abs(state.upper)
        return state.started & (small | state.found), optx.RESULTS.successful

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        # one secant step across the final bracket: the bracket's ends move in steps as
        # the inputs change, the secant root smoothly (finite differences of an event
        # time see a smooth function, as after Newton's method)
        t, ok = _secant_root(state.lower, state.upper, state.f_lower, state.f_upper)
        return jnp.clip(jnp.where(ok & ~state.found, t, state.upper), state.lower, state.upper), aux, {}
