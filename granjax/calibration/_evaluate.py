"""Scores and evaluations: what a report shows of a law with its parameters (the scores,
the model curves, the model at a fit's sampled points), each test simulated once in one
batched run per group (:func:`evaluate`); :func:`scores` and :func:`simulate_test` for a
user's own checks."""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .._jit import filter_jit
from .._state import MaterialState
from .._status import Status
from ..driver import simulate
from ._labdata import LabTest
from ._programs import FIT_OPTIONS, SCORE_POINTS, initial_sigma, prepare_tests, program_for
from ._residuals import group_model_values_compiled, jit_key, model_at_points, simulate_groups_compiled


@dataclass
class Evaluation:
    """What a report shows of one law with its parameters, computed once, by
    :func:`evaluate` (:func:`fit` and :func:`prediction` call it).

    Attributes:
        fitted: the tests the parameters were fitted to (or, for a prediction, scored
            as the fitted role).
        predicted: the tests predicted, never fitted.
        scores: ``{test id: {quantity: {"R2", "RMSE"}, "status": [stage status names]}}``
            at the scoring points (``SCORE_POINTS`` measured control values per test).
        curves: ``{test id: {column: array}}``, the model along each test's path.
        sampled: ``[(group, {quantity: values})]``, the model at the fit's own sampled
            points (the groups of :attr:`FitResult.groups`: the residuals' plot).
    """

    fitted: tuple
    predicted: tuple
    scores: dict
    curves: dict
    sampled: list

    def scores_of(self, role: str) -> dict:
        """The scores of the ``"fitted"`` or the ``"predicted"`` tests."""
        tests = self.fitted if role == "fitted" else self.predicted
        return {t.id: self.scores[t.id] for t in tests}



def simulate_test(law, params, test: LabTest, options=None):
    """Simulate one test along its measured path; returns the trajectory."""
    prog, _ = program_for(test)
    sigma0 = initial_sigma(test)
    state0 = MaterialState(sigma=sigma0, eps=jnp.zeros(3), v=jnp.asarray(1.0 + test.e0), x=None)
    return simulate(law, params, prog, state0, options or FIT_OPTIONS)


def _score(g, vals, status, i) -> dict:
    """R² and RMSE of test ``i`` of group ``g`` (model ``vals``), and its stage status."""
    d = {}
    for q in g.data:
        # indexed on the host (an eager jax index is a compilation per shape)
        y = np.asarray(g.data[q])[i]
        f = np.asarray(vals[q])[i]
        ss_res = float(np.sum((f - y) ** 2))
        ss_tot = float(np.sum((y - y.mean()) ** 2))
        d[q] = {"R2": 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan"),
                "RMSE": float(np.sqrt(ss_res / len(y)))}
    d["status"] = [Status(int(s)).name for s in np.asarray(status)[i]]  # per stage
    return d


def scores(law, params, tests, n_points=SCORE_POINTS, options=None):
    """R² and RMSE per test and compared quantity, at ``n_points`` measured control
    values per test.

    Returns:
        ``{test id: {quantity: {"R2", "RMSE"}, "status": [stage status names]}}``.
    """
    options = options or FIT_OPTIONS
    out = {}
    for g in prepare_tests(tests, n_points):
        vals, status = group_model_values_compiled(law, params, g, options, once=True)
        for i, t in enumerate(g.tests):
            out[t.id] = _score(g, vals, status, i)
    return out


#: the model at a group's sampled points, one compiled program per group structure (not
#: a dozen eager operations, each a compilation the first time in a process); an
#: evaluation runs each once, so it is compiled for one run (``.once``)
_model_at_points_jit = filter_jit(model_at_points)


def _same_paths(a, b) -> bool:
    """Whether two prepared groups hold the same tests in the same order (so the same
    paths: a group's programs, initial states and stops are its tests')."""
    return (a.kind, a.n_seg, a.direction) == (b.kind, b.n_seg, b.direction) and len(a.tests) == len(b.tests) and all(
        s is t for s, t in zip(a.tests, b.tests))


def not_fitted(score_groups, groups):
    """The scoring groups whose trajectories no fitted group already holds."""
    return [g for g in score_groups if not any(_same_paths(g, f) for f in groups)]


def evaluate(law, params, fitted, predicted=(), groups=(), options=None, fitted_runs=()) -> Evaluation:
    """Everything a report shows of ``law`` with ``params``, each model run once.

    Args:
        law: the law.
        params: its parameters.
        fitted: the tests fitted (their role in the report).
        predicted: the tests predicted, never fitted.
        groups: the fit's own prepared groups (:attr:`FitResult.groups`), whose sampled
            model values the residuals' plot shows.
        options: the driver's options (default: :data:`FIT_OPTIONS`; :func:`fit` passes
            its own).
        fitted_runs: ``[(group, trajectories)]`` already computed (:func:`fit`'s
            groups at the optimum, from its last Jacobian): a scoring group of the same
            tests takes them instead of being simulated again.

    Returns:
        An :class:`Evaluation`. Each test is simulated once, in one batched run per
        group of the scoring groups: its trajectory gives its scores, its curve and,
        for a fitted test, its model values at the fit's own sampled points. Each of its
        programs runs once, and is compiled so (:func:`granjax._xla.one_run_options`).
    """
    options = options or FIT_OPTIONS
    fitted, predicted = tuple(fitted), tuple(predicted)
    out_scores, curves, runs = {}, {}, {}
    score_groups = prepare_tests(list(fitted) + list(predicted), SCORE_POINTS)
    known = {id(g): tr for g in score_groups for f, tr in fitted_runs if _same_paths(g, f)}
    simulated = iter(simulate_groups_compiled(law, params, [g for g in score_groups if id(g) not in known], options,
                                              once=True))
    for g in score_groups:
        tr = known[id(g)] if id(g) in known else next(simulated)
        vals = _model_at_points_jit.once(tr, jit_key([g])[0])
        tr = jax.tree_util.tree_map(np.asarray, tr)  # sliced per test on the host
        for i, t in enumerate(g.tests):
            one = jax.tree_util.tree_map(lambda a, i=i: a[i], tr)
            out_scores[t.id] = _score(g, vals, tr.status, i)
            curves[t.id] = one.columns()
            runs[id(t)] = one
    sampled = []
    for g in groups:  # the same trajectories, at the fit's sampled points
        if all(id(t) in runs for t in g.tests):
            tr = jax.tree_util.tree_map(lambda *a: np.stack(a), *[runs[id(t)] for t in g.tests])
            sampled.append((g, _model_at_points_jit.once(tr, jit_key([g])[0])))
        else:  # a group of tests the evaluation does not hold
            sampled.append((g, group_model_values_compiled(law, params, g, options, once=True)[0]))
    return Evaluation(fitted=fitted, predicted=predicted, scores=out_scores, curves=curves, sampled=sampled)


def evaluation_of(res):
    """The :class:`Evaluation` a result holds (a clear error where it holds none)."""
    if res.evaluation is None:
        raise ValueError(f"write_report: the {res.law.name} result holds no evaluation; fit with predict=[...] "
                         "or call granjax.evaluate_fit(result, tests, predicted) first")
    return res.evaluation
