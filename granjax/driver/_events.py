"""The root finder that locates a phase's events within the step that triggered one.

diffrax hands its event root finder one function of ``t`` for all of a phase's events
(stop, switch, bifurcation, domain, lost zone), a tuple with one entry per event, in
which every entry but the first triggered one is zero (diffrax keeps one triggered
event per step; with none triggered every entry is the distance to the step's end). The
sum of the entries is therefore the triggered event's own function, a scalar, and the
event time is its root in ``[t_prev, t_next]``, where it changes sign.

Newton's method (``optx.Newton``) linearises the whole tuple at every iterate, the
bifurcation's zone solve included, and JAX traced that derivative into every program:
without it the undrained program's jaxpr is about 30 % shorter and traces about a third
faster (benchmarks/RESULTS.md; XLA had already removed most of it from the compiled
program, whose size moved by 1 %). Bisection on the bracket the step gives needs only values: about
35 halvings from one step to ``event_tol`` relative, each one evaluation of the dense
output and of the triggered event's function, once per phase. Its evaluations share
one ``vmap`` over two times (:class:`EventBisection`), so the program holds one copy of
the event functions for the root finder instead of three.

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


def _scalar(fn, y, args):
    """The triggered event's value at ``y``: the sum of the tuple's entries."""
    out, aux = fn(y, args)
    return sum(jnp.asarray(a, dtype=float) for a in jax.tree_util.tree_leaves(out)), aux


class EventBisection(optx.AbstractRootFinder):
    """Bisection of the triggered event's function over the step's bracket
    ``options["lower"], options["upper"]`` (which diffrax passes), until the bracket is
    narrower than ``atol + rtol |t|``, then one secant step across it. The side holding
    the root is found from the signs at the bracket's ends (no error check, so no host
    callback).

    Every evaluation goes through one ``vmap`` over two times in :meth:`step`: the
    bracket's ends at the first step, the midpoint (twice) after it. So the program
    holds one copy of the event functions (the bifurcation's zone solve among them) for
    the root finder, not three (init's two ends and the step's midpoint); the values are
    the same."""

    rtol: Any
    atol: Any
    norm: ClassVar = jnp.abs

    def init(self, fn, y, args, options, f_struct, aux_struct, tags):
        lower = jnp.asarray(options["lower"], dtype=float)
        upper = jnp.asarray(options["upper"], dtype=float)
        zero = jnp.zeros((), dtype=float)
        return _State(lower=lower, upper=upper, f_lower=zero, f_upper=zero, started=jnp.asarray(False))

    def step(self, fn, y, args, options, state, tags):
        mid = state.lower + 0.5 * (state.upper - state.lower)
        at = jnp.where(state.started, jnp.stack([mid, mid]), jnp.stack([state.lower, state.upper]))
        values, aux = jax.vmap(lambda t: _scalar(fn, t, args))(at)
        aux = jax.tree_util.tree_map(lambda a: a[0], aux)
        value = values[0]
        # the root lies on the side where the sign differs from the lower end's
        left = jnp.sign(value) != jnp.sign(state.f_lower)
        bisected = _State(lower=jnp.where(left, state.lower, mid), upper=jnp.where(left, mid, state.upper),
                          f_lower=jnp.where(left, state.f_lower, value), f_upper=jnp.where(left, value, state.f_upper),
                          started=jnp.asarray(True))
        ends = _State(lower=state.lower, upper=state.upper, f_lower=values[0], f_upper=values[1],
                      started=jnp.asarray(True))
        new = jax.tree_util.tree_map(lambda a, b: jnp.where(state.started, a, b), bisected, ends)
        return new.upper, new, aux

    def terminate(self, fn, y, args, options, state, tags):
        small = jnp.abs(state.upper - state.lower) < self.atol + self.rtol * jnp.abs(state.upper)
        return state.started & small, optx.RESULTS.successful

    def postprocess(self, fn, y, aux, args, options, state, tags, result):
        # one secant step across the final bracket: the bracket's ends move in steps of
        # its width as the inputs change, the secant root smoothly (finite differences of
        # an event time see a smooth function, as after Newton's method)
        df = state.f_upper - state.f_lower
        ok = df != 0
        t = state.lower - state.f_lower * (state.upper - state.lower) / jnp.where(ok, df, 1.0)
        return jnp.clip(jnp.where(ok, t, state.upper), state.lower, state.upper), aux, {}
