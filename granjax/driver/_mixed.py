"""The increments of a stage's rows at one state: the law's response (:mod:`granjax.laws._response`
holds the reduction and the solves), for a point query outside an integration."""

from __future__ import annotations

import jax.numpy as jnp

from .._jit import leaf_jit
from ..laws import (
    Reduction as Reduction,
    newton as newton,
    reduce_rows as reduce_rows,
    solve3 as solve3,
    zone_scale as zone_scale,
)


def increments(law, params, S, E, b, sigma, v, x, before_switch=False):
    """Increments of rows ``S dsig + E deps = b`` at one state: every zone solved, the
    admissible one picked. Returns ``(dsig, deps, zone, n_admissible, det)``; ``det``
    has the sign of the 6x6 mixed system's determinant and lies in ``[-1, 1]``."""
    red = law.row_reduction(params, S, E, sigma, v, x)
    return law.row_response(params, red, b, sigma, v, x, before_switch)


def _response(law, params, S, E, b, sigma, v, x):
    sigma = jnp.asarray(sigma, dtype=float)
    v = jnp.asarray(v, dtype=float)
    x = law.init_internal(params, sigma, v) if x is None else x
    dsig, deps, zone, n_adm, _ = increments(law, params, S, E, b, sigma, v, x)
    return dsig, deps, zone, n_adm


#: one compiled program per law structure (leaf_jit: the rows, the state and the
#: parameters' values are its inputs): an eager call costs microseconds, not the
#: hundreds of eager operations of the zone solve (about 0.2 s a call)
_response_jit = leaf_jit(_response, static_numbers=(0,), frozen=(0,))


def response(law, params, stage, sigma, v, x=None, tau=0.0):
    """Instantaneous increments ``(dsig, deps, zone, n_admissible)`` of a stage at a state.

    The exact tangent response of the mixed system (per unit ``t``), e.g. the
    dilatancy ``-depsv/deps1`` at the origin of a drained test. Jitted: the law's
    structure keys the compilation; the stage's rows, the state and the parameters are
    inputs, so any stage of one law shares one program (under ``jit``, ``vmap`` or
    ``grad`` too).
    """
    return _response_jit(law, params, stage.S, stage.E, stage.rate(tau), sigma, v, x)
