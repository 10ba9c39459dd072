"""Calibration: exact-gradient fitting of a law to lab tests.

:func:`fit` prepares the tests (:mod:`._programs`), searches the parameter space
(:mod:`._space`) with Levenberg-Marquardt on the residual Jacobian from ``jax.jacfwd``
through diffrax (``ForwardMode``: exact derivatives, cheap for a handful of parameters)
or with Adam, then computes at the optimum the standard errors (``s^2 (J^T J)^-1`` in
physical parameters, ``s^2 = SSR / (m - k)``), the convergence diagnostics, and
everything a report shows (:func:`evaluate`): the scores, the model curves and the
model at the sampled points of every fitted and predicted test. Results flow one way:
the report formats what the :class:`FitResult` holds and runs no model."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .._state import as_leaves
from .._status import StopReason
from ..driver import FIRST_PASS_STEPS, with_max_steps
from ._optimise import adam, levenberg_marquardt, not_informed
from ._settings import FitSettings, settings_from
from ._uncertainty import laplace, warm_up_bands
from ._programs import FIT_OPTIONS, SCORE_POINTS, prepare_tests
from ._residuals import (
    _loss_and_grad,
    _residuals_and_jacobian,
    simulate_groups_compiled,
    jacobian_unflatten,
    jit_key,
    residuals_of_runs_compiled,
)
from ._space import Space, fit_bounds
from ._evaluate import Evaluation, evaluate, not_fitted
from .._runtime import Background, call_exported, prepare_exported


@dataclass
class FitResult:
    """A fit (or a prediction: nothing free) and everything computed from it.

    ``evaluation`` holds the scores and curves of the fitted and predicted tests
    (:class:`Evaluation`); a report formats it and runs no model.
    """

    law: object
    params: dict
    free: tuple
    theta: jnp.ndarray
    loss: float
    se: dict
    correlation: np.ndarray
    starts: list
    history: list
    groups: list
    seconds: float
    n_residuals: int
    method: str
    #: why the best start's optimiser stopped (a :class:`~granjax.StopReason`, a string)
    stop_reason: StopReason = StopReason.MAX_ITER
    #: convergence diagnostics: gradient norm, condition number of J^T J, parameters on
    #: a bound (their standard errors are meaningless there)
    diagnostics: dict = dataclasses.field(default_factory=dict)
    #: the scores, curves and sampled model values a report shows (:func:`evaluate`)
    evaluation: Evaluation | None = None
    #: the uncertainty at the level the settings asked for (``FitSettings.uncertainty``;
    #: :func:`granjax.calibration._uncertainty.laplace`), None without one
    uncertainty: dict | None = None


#: A parameter closer to a bound than this (relative to the bound interval) is "on" it.
ON_BOUND = 1e-3


def diagnose(space, theta, r, J_theta, J_phys):
    """Convergence diagnostics at the optimum: the gradient, the condition of ``J^T J``,
    the parameters on a bound and those the fitted tests do not inform (their column of
    ``J_theta`` is round-off: :func:`~granjax.calibration._optimise.not_informed`; the
    optimiser left them at their start)."""
    g = np.asarray(J_theta).T @ np.asarray(r)
    A = J_phys.T @ J_phys
    with np.errstate(all="ignore"):
        sv = np.linalg.svd(np.nan_to_num(A), compute_uv=False) if A.size else np.zeros(0)
    cond = float(sv[0] / sv[-1]) if sv.size and sv[-1] > 0 else float("inf") if sv.size else float("nan")
    phys = space.to_phys(theta)
    on_bound = []
    for k in space.names:
        b = space.bounds[k]
        if b is None:
            continue
        lo, hi = b
        x = float(phys[k])
        if min(x - lo, hi - x) < ON_BOUND * (hi - lo):
            on_bound.append(k)
    return {"grad_norm": float(np.max(np.abs(g))) if g.size else 0.0,
            "grad_norm_relative": float(np.max(np.abs(g)) / max(float(np.asarray(r) @ np.asarray(r)), 1e-300))
            if g.size else 0.0,
            "cond_JtJ": cond, "on_bound": on_bound,
            "not_informed": [k for k, held in zip(space.names, not_informed(J_theta)) if held]}


def standard_errors(J, ssr, held):
    """Standard errors and correlations of the parameters from the Jacobian ``J`` of the
    residuals in physical parameters at the optimum (``ssr``: their sum of squares).

    A parameter on a bound or not informed by the data (``held``) has no meaningful
    standard error (NaN): its column (round-off, or where the bounded map saturates,
    ``dphi/dtheta -> 0``, not even finite) is left out, and the others' errors are those
    with it held at its value."""
    m, k = J.shape
    keep = np.array([not h for h in held], dtype=bool) & np.all(np.isfinite(J), axis=0)
    se, corr = np.full(k, np.nan), np.full((k, k), np.nan)
    idx = np.flatnonzero(keep)
    if idx.size:
        Jk = J[:, idx]
        s2 = ssr / max(m - idx.size, 1)
        try:
            cov = s2 * np.linalg.inv(Jk.T @ Jk)
        except np.linalg.LinAlgError:
            return se, corr
        sk = np.sqrt(np.clip(np.diag(cov), 0, None))
        se[idx] = sk
        with np.errstate(all="ignore"):
            corr[np.ix_(idx, idx)] = cov / np.outer(sk, sk)
    return se, corr


def fit(law, tests, settings: FitSettings | None = None, *, start=None, predict=(), options=None, log=print,
        on_iter=None, evaluate_tests=True, on_traced=None, **changes) -> FitResult:
    """Fit the free parameters of ``law`` to ``tests``; returns a :class:`FitResult`.

    Args:
        law: the law.
        tests: the :class:`LabTest` s fitted.
        settings: how the fit searches and weighs (:class:`FitSettings`: free set,
            bounds, method, starts, seed, points per test, step limit, weights);
            default: its defaults.
        start: start values (the law's defaults for the rest).
        predict: tests predicted with the fitted parameters and scored, never fitted.
        options: the driver's options (default: :data:`FIT_OPTIONS`).
        log: where progress goes (``None``: nowhere).
        on_iter: a checkpoint hook (below).
        evaluate_tests: compute the report's evaluation at the optimum (below).
        on_traced: called (with no argument) once the fit's own program is traced,
            before it compiles (below).
        **changes: fields of :class:`FitSettings` over ``settings``
            (``fit(law, tests, free=("M",), n_points=30)``).

    ``on_iter(start, params, loss, history)`` is called after every accepted step with the
    physical parameters reached (a checkpoint: ``granjax calibrate`` writes it to
    ``progress.json`` so that an interrupted fit loses nothing and ``--resume`` goes on).

    ``on_traced()`` is called once, where the fit's program has been traced and before it
    compiles (where the command line exports programs; elsewhere before anything is
    traced): work started there (the command line's comparison fits) traces beside the
    fit's compilation instead of taking turns with its tracing under Python's lock.

    At the optimum it computes everything a report shows (:func:`evaluate`: the scores
    and curves of ``tests`` and of the ``predict`` tests, and the model at the fit's
    sampled points) into :attr:`FitResult.evaluation`; ``evaluate_tests=False`` skips
    that (a fit whose parameters alone are wanted: a loop of fits, say).
    """
    t0 = time.perf_counter()
    settings = settings_from(settings, changes)
    base, free, space = _start_point(law, settings, start)
    options = options or FIT_OPTIONS
    groups = prepare_tests(tests, settings.n_points, settings.test_weights, settings.quantity_weights,
                           kind_weights=settings.kind_weights)
    key_groups = jit_key(groups)
    base_leaves = as_leaves({k: jnp.asarray(v, dtype=float) for k, v in base.items()})
    options = as_leaves(options)

    # exported where the command line enables it (its programs hold no host callback,
    # granjax/_checks.py); otherwise a plain call. Each evaluation runs first with the
    # first pass's step budget (a smaller dense-output buffer per run: half the time of
    # an evaluation), and with the options' own once a run needed more: the same values.
    budget = [with_max_steps(options, min(FIRST_PASS_STEPS, options.max_steps))]

    unflatten = jacobian_unflatten(law, base_leaves, key_groups)
    runs = {}  # the fitted groups' trajectories at the last theta evaluated

    def evaluate_with(opts, th):
        return call_exported("residuals_and_jacobian", _residuals_and_jacobian,
                             (law, base_leaves, space, key_groups, opts, th), unflatten)

    def r_and_J(th):
        r, J, ran_out, trs = evaluate_with(budget[0], th)
        if budget[0].max_steps < options.max_steps and bool(ran_out):
            budget[0] = options  # from here on, for the rest of this fit
            r, J, _, trs = evaluate_with(options, th)
        runs["last"] = trs
        return r, J

    theta0 = space.to_theta(base)
    # the evaluation's programs (scores and curves of every fitted and predicted test)
    # depend on the structures alone: they are traced and compiled in a background
    # thread, by one run at the start, while the fit's own program compiles (XLA
    # compiles without Python's lock; tracing holds it, so the fit's program is traced
    # first, where it is exported)
    prepare_exported("residuals_and_jacobian", _residuals_and_jacobian,
                     (law, base_leaves, space, key_groups, budget[0], theta0), unflatten)
    if on_traced is not None:
        on_traced()
    # (the fitted groups' own trajectories come with the Jacobian at the optimum: only
    # the scoring groups that are not a fitted group's tests are simulated apart; each of
    # those programs runs once, and is compiled so). An uncertainty's bands run programs
    # of their own (vmapped over its samples), compiled beside the fit's too.
    prefetch = Background(simulate_groups_compiled, law, base,
                          not_fitted(prepare_tests(list(tests) + list(predict), SCORE_POINTS), groups),
                          options, once=True) if evaluate_tests else None
    bands = (Background(warm_up_bands, law, base, list(tests) + list(predict), options, settings.samples)
             if evaluate_tests and settings.uncertainty != "none" else None)

    grad_options = dataclasses.replace(options, adjoint="auto")  # forward mode inside, for a fit's few parameters

    def loss_and_grad(t):  # jax.grad of the loss (Adam)
        return _loss_and_grad(law, base_leaves, space, key_groups, grad_options, t)

    results = _search(r_and_J, loss_and_grad, space, theta0, base, settings, log, on_iter)
    best = min(results, key=lambda d: d["loss"] if np.isfinite(d["loss"]) else np.inf)
    params = dict(base, **best["params"])
    # standard errors in physical parameters, by the chain rule from the same Jacobian:
    # dr/dphi = dr/dtheta / (dphi/dtheta) (the map is diagonal)
    r_opt, J_theta = r_and_J(best["theta"])
    fitted_runs = list(zip(groups, runs["last"]))
    dphi = np.asarray(jax.jvp(space.to_phys_vector, (best["theta"],), (jnp.ones_like(best["theta"]),))[1])
    J = np.asarray(J_theta) / np.where(dphi != 0, dphi, np.nan)[None, :]
    m = J.shape[0]
    ssr = float(np.sum(np.asarray(r_opt) ** 2))
    diagnostics = diagnose(space, best["theta"], r_opt, J_theta, J)
    held = set(diagnostics["on_bound"]) | set(diagnostics["not_informed"])
    se, corr = standard_errors(J, ssr, [name in held for name in free])
    if prefetch is not None:
        prefetch.wait()  # before the evaluation, which then compiles nothing
    evaluation = evaluate(law, params, tests, predict, groups, options, fitted_runs) if evaluate_tests else None
    uncertainty = None
    if bands is not None:
        bands.wait()  # before the bands, which then compile nothing
    if evaluate_tests:
        uncertainty = _uncertainty(settings, log, law, params, space, best["theta"], r_opt, J_theta, groups, tests,
                                   predict, options)
    return FitResult(law=law, params=params, free=free, theta=best["theta"], loss=ssr,
                     se={name: float(se[i]) for i, name in enumerate(free)}, correlation=corr,
                     starts=[{k_: v for k_, v in d.items() if k_ != "theta"} for d in results],
                     history=best["history"], groups=groups, seconds=time.perf_counter() - t0,
                     n_residuals=m, method=settings.method, stop_reason=best["stop_reason"],
                     diagnostics=diagnostics, evaluation=evaluation, uncertainty=uncertainty)


def _start_point(law, settings, start):
    """The full parameter set a fit starts from (the law's defaults under ``start``), the
    free names and their :class:`Space`; errors name a free name the law lacks or a
    start outside its bounds."""
    base = dict(law.default_params())
    base.update(start or {})
    free = tuple(settings.free or law.default_free() or base)
    unknown = [k for k in free if k not in base]
    if unknown:
        raise ValueError(f"fit: free parameter(s) {unknown} not parameters of law {law.name!r} "
                         f"({', '.join(law.parameter_names())})")
    space = Space(free, fit_bounds(law, settings.bounds))
    for k in free:
        b = space.bounds[k]
        if b is not None and not (b[0] < float(base[k]) < b[1]):
            raise ValueError(f"fit: start {k} = {base[k]} outside its bounds {b}")
    law.check_param_values(base)
    return base, free, space


def _search(r_and_J, loss_and_grad, space, theta0, base, settings, log, on_iter):
    """The optimiser from each start (the first at ``theta0``, the others perturbed by
    ``N(0, 0.5)`` in the unbounded coordinates, seeded): one result dict per start."""
    rng = np.random.default_rng(settings.seed)
    results = []
    for s in range(settings.starts):
        th = theta0 if s == 0 else theta0 + jnp.asarray(rng.normal(0.0, 0.5, theta0.shape))
        if log:
            log(f"  start {s + 1}/{settings.starts}: "
                + ", ".join(f"{k}={float(v):.4g}" for k, v in space.to_phys(th).items()))
        hook = None
        if on_iter is not None:
            def hook(t, loss, hist, s=s):
                on_iter(s, dict(base, **{k: float(v) for k, v in space.to_phys(t).items()}), loss, list(hist))
        if settings.method == "lm":
            th, loss, hist, n_eval, reason = levenberg_marquardt(r_and_J, th, max_iter=settings.max_iter, log=log,
                                                                 on_iter=hook)
        else:
            th, loss, hist, n_eval, _ = adam(loss_and_grad, th, steps=settings.max_iter * 5, log=log, on_iter=hook)
            th, loss, hist2, n2, reason = levenberg_marquardt(r_and_J, th, max_iter=10, log=log, on_iter=hook)
            hist, n_eval = hist + hist2, n_eval + n2
        results.append(dict(theta=th, loss=loss, history=hist, n_eval=n_eval, stop_reason=reason,
                            params={k: float(v) for k, v in space.to_phys(th).items()}))
    return results


def _uncertainty(settings, log, law, params, space, theta, r_opt, J_theta, groups, tests, predict, options):
    """The uncertainty at the level ``settings.uncertainty`` asks for (None without one)."""
    n_tests = len(tests) + len(predict)
    if settings.uncertainty == "laplace":
        if log:
            log(f"uncertainty: the Laplace level, {settings.samples} samples over {n_tests} test(s)")
        return laplace(law, params, space, theta, r_opt, J_theta, groups, tests, predict, options,
                       samples=settings.samples, seed=settings.seed)
    if settings.uncertainty == "nuts":
        from ._nuts import nuts

        if log:
            log(f"uncertainty: NUTS, {settings.chains} chains of {settings.warmup} warm-up steps and "
                f"{settings.draws // settings.chains} draws, {settings.samples} of them over {n_tests} test(s)"
                + ("" if settings.seconds is None else f", within {settings.seconds:g} s"))
        return nuts(law, params, space, theta, r_opt, J_theta, groups, tests, predict, options,
                    samples=settings.samples, seed=settings.seed, chains=settings.chains,
                    warmup=settings.warmup, draws=settings.draws, seconds=settings.seconds, log=log)
    return None


# --- predictions -------------------------------------------------------------------------
def prediction(law, params, tests, settings: FitSettings | None = None, *, predict=(), options=None,
               **changes) -> FitResult:
    """``law`` with ``params`` on ``tests``, nothing fitted, as a :class:`FitResult` with no
    free parameter (its loss on the same residuals as :func:`fit`, sampled and weighed
    by ``settings`` and ``changes`` as there): the comparison of a report when a law is
    predicted, not refitted."""
    t0 = time.perf_counter()
    settings = settings_from(settings, changes)
    params = {k: float(v) for k, v in dict(law.default_params(), **params).items() if k in law.parameter_names()}
    law.check_param_values(params)
    groups = prepare_tests(tests, settings.n_points, settings.test_weights, settings.quantity_weights,
                           kind_weights=settings.kind_weights)
    options = options or FIT_OPTIONS
    # each group runs once, in the evaluation's own program: the loss is computed from the
    # same trajectories that the evaluation scores
    runs = simulate_groups_compiled(law, params, groups, options, once=True)
    r = np.asarray(residuals_of_runs_compiled(groups, runs))
    evaluation = evaluate(law, params, tests, predict, groups, options, fitted_runs=list(zip(groups, runs)))
    return FitResult(law=law, params=params, free=(), theta=jnp.zeros(0), loss=float(r @ r), se={},
                     correlation=np.zeros((0, 0)), starts=[], history=[], groups=groups,
                     seconds=time.perf_counter() - t0, n_residuals=int(r.size), method="none (prediction)",
                     stop_reason=StopReason.PREDICTION, evaluation=evaluation)


def evaluate_fit(result: FitResult, fitted=None, predicted=(), options=None) -> FitResult:
    """``result`` with its :attr:`~FitResult.evaluation` computed on ``fitted`` (default:
    the tests it was fitted to) and ``predicted`` tests: what :func:`granjax.write_report`
    formats."""
    fitted = [t for g in result.groups for t in g.tests] if fitted is None else list(fitted)
    return dataclasses.replace(result, evaluation=evaluate(result.law, result.params, fitted, predicted,
                                                           result.groups, options))
