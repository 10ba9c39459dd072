"""The loss: every group's model values at its sampled points (one vmapped simulation per
group), the weighted residual vector, and its Jacobian in one forward-mode pass."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .._jit import filter_jit, leaf_jit
from .._rows import chunk_rows, padded
from .._runtime import Background, call_exported, trajectory_structure, trajectory_unflatten
from .._state import MaterialState, as_leaves
from .._status import Status
from ..driver import simulate
from ._programs import FIT_OPTIONS, Prepared, _with_stops
from ._space import Space


def model_at(traj, quantity, eps1, direction=1):
    """The model's ``quantity`` (a column of :data:`granjax.COLUMNS`, or ``"e"``) at the
    measured axial strains ``eps1`` of a test: the trajectory's saved points interpolated
    on its axial strain, the padding beyond ``valid`` ignored (a shorter run holds its
    last value). ``direction`` -1: an extension test, whose ``eps1`` falls. Pure JAX: the
    loss of a shear test in research code, and the calibration's own residuals.

    Example::

        traj = granjax.simulate(law, params, prog, s0)
        loss = jnp.sum((granjax.model_at(traj, "q", eps1_data) - q_data) ** 2)
    """
    col = traj.e if quantity == "e" else traj.column(quantity)
    xp = jax.lax.cummax(jnp.where(traj.valid, direction * traj.eps[:, 0], -jnp.inf))
    xp = jnp.where(jnp.isfinite(xp), xp, direction * traj.eps[0, 0])
    return jnp.interp(direction * jnp.asarray(eps1), xp, col)


def _interp_column(tr, x, seg, kind, quantity, n_seg, direction=1):
    """Model ``quantity`` at measured control values ``x`` (segment ``seg``): a shear test's
    at its ``eps1`` (:func:`model_at`), an oedometer's at its ``sig1`` per loading or
    unloading segment."""
    if kind != "oedometric":
        return model_at(tr, quantity, x, direction)
    valid = tr.valid
    col = tr.e if quantity == "e" else tr.column(quantity)
    out = jnp.zeros_like(x)
    s1 = tr.sigma[:, 0]
    for k in range(n_seg):
        in_k = valid & (tr.stage == k)
        # loading segments have increasing s1, unloading decreasing: interpolate on +-s1
        sign = jnp.where(jnp.sum(jnp.where(in_k, jnp.sign(jnp.gradient(s1)), 0.0)) >= 0, 1.0, -1.0)
        xp = jax.lax.cummax(jnp.where(in_k, sign * s1, -1e30))
        out = jnp.where(seg == k, jnp.interp(sign * x, xp, _held_outside(col, in_k)), out)
    return out


def _held_outside(col, inside):
    """``col`` with its first value inside the mask held before it and its last value
    after it: a point at or beyond a segment's end (a reversal, which the segment's event
    reaches only to its tolerance) takes the segment's own end value, not a later
    segment's."""
    idx = jnp.arange(col.shape[0])
    first = jnp.min(jnp.where(inside, idx, col.shape[0] - 1))
    last = jnp.max(jnp.where(inside, idx, 0))
    held = jnp.where(idx < first, col[first], jnp.where(idx > last, col[last], col))
    return jnp.where(jnp.any(inside), held, col)  # a segment the run never reached: as before


def simulate_group(law, params, g: Prepared, options):
    """Trajectories of every test of a group along its measured path, one test after the
    other (``lax.map``: one copy of the path's program, whatever the number of tests).

    Not ``vmap``: a batched ``while_loop`` is traced and batched again until JAX knows
    which of its carries are batched, at every level of diffrax's nested loops, and then
    every lane runs until the slowest has finished. For a lab group (2 to 30 tests) the
    loop over tests traces in a third to two thirds of the time, compiles faster and
    runs faster; a sweep's thousands of
    paths are where ``vmap`` pays (:mod:`granjax.sweep`)."""

    return _tests_loop(law, params, g.program, g.state0.sigma, g.state0.v, g.stops, options)


def _tests_of_a_group(law, params, program, sigma, v, stops, options):
    def one(inputs):
        sigma, v, stops = inputs
        prog = _with_stops(program, stops)
        return simulate(law, params, prog, MaterialState(sigma=sigma, eps=jnp.zeros(3), v=v, x=None), options)

    return jax.lax.map(one, (sigma, v, stops))


# jitted as simulate is (granjax/_jit.py: parameters, Python numbers included, are inputs):
# a loop traced eagerly would hold them as constants, one program per value
_tests_loop = leaf_jit(_tests_of_a_group, static_numbers=(0,), frozen=(0, 2, 6))


def model_at_points(tr, g: Prepared):
    """Model values of every compared quantity at the sampled points (batched trajectories)."""
    def one(tr_i, x, seg):
        return {q: _interp_column(tr_i, x, seg, g.kind, q, g.n_seg, g.direction) for q in g.data}

    return jax.vmap(one)(tr, g.x, g.seg)


def group_model_values(law, params, g: Prepared, options):
    """``(values, status)`` of a group: model values at the sampled points, stage status."""
    tr = simulate_group(law, params, g, options)
    return model_at_points(tr, g), tr.status


def jit_key(groups):
    """Groups without what must not key a compilation: the tests themselves (objects,
    compared by identity) leave, their arrays stay leaves."""
    return [dataclasses.replace(g, tests=()) for g in groups]


def path_key(g: Prepared) -> Prepared:
    """A group with only what its trajectories read (its program, initial states and
    stops): the measured points, data and weights leave, so that the trajectories of
    one set of paths compile once whatever the points compared along them (a fit's
    ``n_points``, its weights, the report's scores and figures)."""
    return dataclasses.replace(g, x=None, seg=None, data={}, weight={}, tests=())


_simulate_group_jit = filter_jit(simulate_group)


def simulate_group_compiled(law, params, g: Prepared, options, once=False):
    """:func:`simulate_group` under one ``filter_jit`` (reused by scores, plots,
    reports), from an exported program where the command line enabled them
    (:func:`granjax._runtime._export.call_exported`). ``once``: the program runs once
    (an evaluation's scores and curves), and is compiled so
    (:func:`granjax._xla.one_run_options`)."""
    params, options = as_leaves(({k: np.asarray(v, dtype=float) for k, v in params.items()}, options))
    x0 = jax.eval_shape(law.init_internal, params, g.state0.sigma[0], g.state0.v[0])  # its structure
    return call_exported("simulate_group", _simulate_group_jit, (law, params, path_key(g), options),
                         trajectory_unflatten(x0), once=once)


def simulate_groups_compiled(law, params, groups, options, once=False):
    """:func:`simulate_group_compiled` of each of ``groups``, each in its own thread, so
    that their programs compile side by side: XLA compiles without Python's lock, and a
    first evaluation (a drained and an undrained group, say) waits for its longest
    program, not for their sum."""
    groups = list(groups)
    if len(groups) < 2:
        return [simulate_group_compiled(law, params, g, options, once) for g in groups]
    runs = [Background(simulate_group_compiled, law, params, g, options, once) for g in groups]
    return [run.result() for run in runs]


def group_model_values_compiled(law, params, g: Prepared, options, once=False):
    tr = simulate_group_compiled(law, params, g, options, once)
    return model_at_points(tr, g), tr.status


@filter_jit
def _group_values_of_each(law, params, g: Prepared, options):
    return jax.vmap(lambda p: group_model_values(law, p, g, options))(params)


#: parameter sets per vmapped call of :func:`group_model_values_of_each`
SETS_PER_CALL = 50


def group_model_values_of_each(law, param_sets, g: Prepared, options, per_call=SETS_PER_CALL):
    """:func:`group_model_values` of each of ``param_sets`` (dicts of the same names: an
    uncertainty's samples), ``per_call`` sets to a vmapped call (the last call padded with
    the last set, so that any number of sets compiles one program, exported where the
    command line enables it). Returns ``(values, status)`` as NumPy arrays: ``{quantity:
    (sets, tests, points)}`` and ``(sets, tests, stages)``."""
    names = list(param_sets[0])
    rows = np.array([[float(p[k]) for k in names] for p in param_sets])
    per_call = chunk_rows(per_call, len(rows))
    key, options = jit_key([g])[0], as_leaves(options)
    values, status = {}, []
    for lo in range(0, len(rows), per_call):
        part = padded(rows[lo:lo + per_call], per_call)
        vals, st = call_exported("group_values_of_each", _group_values_of_each,
                                 (law, {k: part[:, i] for i, k in enumerate(names)}, key, options))
        n = min(per_call, len(rows) - lo)
        for q, v in vals.items():
            values.setdefault(q, []).append(np.asarray(v)[:n])
        status.append(np.asarray(st)[:n])
    return {q: np.concatenate(v) for q, v in values.items()}, np.concatenate(status)


def residual_fn(law, base_params, space, groups, options):
    """Residual vector as a function of ``theta`` (``space``: a :class:`Space`, or a tuple
    of names for physical coordinates)."""
    to_phys = space.to_phys if isinstance(space, Space) else (lambda th: {k: th[i] for i, k in enumerate(space)})

    def r(theta):
        return residuals(law, dict(base_params, **to_phys(theta)), groups, options)

    return r


def residual_order(g: Prepared) -> list:
    """The order of a group's quantities in the residual vector: sorted, as JAX orders a
    dict's keys when it flattens one, so that the vector is the same eager and jitted."""
    return sorted(g.data)


def residuals(law, params, groups, options=FIT_OPTIONS):
    """The weighted residual vector of prepared test ``groups`` (:func:`~granjax.prepare_tests`): model
    minus data at every sampled point, scaled per test and quantity. A pure JAX function
    of ``law`` and ``params``: differentiate it with respect to the parameters, or to a
    law's own arrays (a neural nu-law) with ``eqx.filter_grad`` (use
    ``Options(adjoint="auto")``, which takes the reverse mode for many parameters)."""
    return _residuals_and_ran_out(law, params, groups, options)[0]


def _residuals_and_ran_out(law, params, groups, options):
    """:func:`residuals`, and whether a run of a group ran out of ``options.max_steps``."""
    res, ran_out, _ = _residuals_ran_out_and_runs(law, params, groups, options)
    return res, ran_out


def _residuals_ran_out_and_runs(law, params, groups, options):
    """:func:`_residuals_and_ran_out`, and each group's trajectories."""
    runs = tuple(simulate_group(law, params, g, options) for g in groups)
    ran_out = jnp.asarray(False)
    for tr in runs:
        ran_out = ran_out | jnp.any(tr.status == Status.MAX_STEPS.code)
    return residuals_of_runs(groups, runs), ran_out, runs


def residuals_of_runs(groups, runs):
    """The weighted residual vector of ``groups`` (:func:`residuals`) from their
    trajectories ``runs``, one batch per group, already computed."""
    parts = []
    for g, tr in zip(groups, runs):
        vals = model_at_points(tr, g)
        for q in residual_order(g):
            parts.append(((vals[q] - g.data[q]) * g.weight[q][:, None]).ravel())
    return jnp.concatenate(parts)


_residuals_of_runs_jit = filter_jit(residuals_of_runs)


def residuals_of_runs_compiled(groups, runs):
    """:func:`residuals_of_runs` as one compiled program (the groups' tests, objects,
    do not key it)."""
    return _residuals_of_runs_jit(jit_key(groups), runs)


@filter_jit
def _residuals_and_jacobian(law, base, space, groups, options, theta):
    """``(r, dr/dtheta, ran_out, runs)`` in one forward-mode pass (the value rides along
    as ``aux``): one compilation per problem structure, reused by every start, iteration
    and fit. ``ran_out``: a run ran out of ``options.max_steps`` (a fit's first-pass
    budget, :data:`~granjax.driver._options.FIRST_PASS_STEPS`, is then not enough).
    ``runs``: each group's trajectories at ``theta`` (the primal runs the Jacobian
    rides on), so that the evaluation at the optimum simulates no fitted group again."""

    def r(th):
        res, ran_out, runs = _residuals_ran_out_and_runs(law, dict(base, **space.to_phys(th)), groups, options)
        return res, (res, ran_out, runs)

    J, (res, ran_out, runs) = jax.jacfwd(r, has_aux=True)(theta)
    return res, J, ran_out, runs


def jacobian_unflatten(law, params, groups):
    """Rebuild :func:`_residuals_and_jacobian`'s output from an exported program's list
    of leaves (its trajectories are modules: :func:`trajectory_unflatten` per group)."""
    structures = [trajectory_structure(jax.eval_shape(law.init_internal, params, g.state0.sigma[0], g.state0.v[0]))
                  for g in groups]

    def unflatten(leaves):
        res, J, ran_out, rest, runs = leaves[0], leaves[1], leaves[2], leaves[3:], []
        for structure in structures:
            runs.append(jax.tree_util.tree_unflatten(structure, rest[:structure.num_leaves]))
            rest = rest[structure.num_leaves:]
        return res, J, ran_out, tuple(runs)

    return unflatten


@filter_jit
def _loss_and_grad(law, base, space, groups, options, theta):
    return jax.value_and_grad(lambda th: jnp.sum(residuals(law, dict(base, **space.to_phys(th)), groups, options) ** 2))(theta)
