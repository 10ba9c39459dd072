"""The uncertainty of a fit, at the Laplace level: a likelihood that states its noise, the
Gaussian at the optimum in the fit's own coordinates, its samples run over every fitted and
predicted test, and the bands' coverage of the measured points.

The likelihood. Each measured point ``y`` of quantity ``q`` in a test of kind ``k`` is the
model ``f`` plus noise proportional to the test's scale of ``q`` (the residuals' scale,
:func:`~granjax.calibration._programs.residual_scale`: a stress's largest magnitude in the
test, a strain's range over its group): ``(y - f) / scale ~ N(0, sigma[k, q]^2)``. The
relative noise levels ``sigma[k, q]`` are estimated with the parameters, from the fit's
residuals at the optimum (their mean square over each kind and quantity, corrected for
the fitted parameters' degrees of freedom), not assumed. The user's weights shape the
fit's loss, not the likelihood: a point a weight of 0 leaves out of the fit is left out
of it too.

The prior. Uniform in each bounded parameter on its fit bounds (the parameter table's, or
``[fit.bounds]``), log-uniform in each positive unbounded one: in the fit's unbounded
coordinates ``theta`` (``phi = lo + (hi - lo) sigmoid(theta)``, ``phi = exp(theta)``) the
first is the density ``sigmoid(theta) (1 - sigmoid(theta))``, the second flat.

The Laplace level. The posterior in ``theta`` is approximated by the Gaussian at the fit's
optimum whose precision is the Gauss-Newton Hessian of the negative log posterior,
``J^T diag(1 / sigma^2) J`` (``J``: the relative errors' Jacobian, the fit's own) plus the
prior's curvature ``2 s (1 - s)`` on the bounded coordinates. Samples are drawn there and
mapped back through the bounds, so that every sample lies inside them.

Bands and coverage. Each sample is run over every fitted and predicted test at the
scoring points; the 5-95 % band of the model, and of the model plus the noise of its kind
and quantity, per point. A kind that was never fitted has no noise level of its own: it
takes the largest level of the same quantity among the fitted kinds, else the largest of
a fitted quantity of the same family (stresses, or strains and void ratio), and the report
names where each came from. The coverage of a test is
the fraction of its measured points inside its 90 % predictive band.
"""

from __future__ import annotations

import time

import numpy as np

from ._kinds import STRESS_LIKE
from ._programs import SCORE_POINTS, prepare_tests, residual_scale
from .._rows import chunk_rows
from ._residuals import SETS_PER_CALL, group_model_values_of_each, residual_order

#: The uncertainty levels a fit offers (``"none"``: the fit's point estimate alone).
UNCERTAINTY_METHODS = ("none", "laplace", "nuts")

#: The band's quantiles: a 90 % interval.
BAND = (0.05, 0.95)


def residual_blocks(groups):
    """Per entry of the fit's residual vector (in :func:`~granjax.residuals`' order): its
    block ``(kind, quantity)`` and the factor that turns it into the relative error
    ``(model - data) / scale`` (NaN where a weight of 0 leaves the point out)."""
    blocks, factor = [], []
    for g in groups:
        for q in residual_order(g):
            data, w = np.asarray(g.data[q]), np.asarray(g.weight[q], dtype=float)
            scale = residual_scale(q, data)
            with np.errstate(divide="ignore", invalid="ignore"):
                f = np.where(w > 0, 1.0 / (w * scale), np.nan)
            factor.append(np.repeat(f, data.shape[1]))
            blocks += [(g.kind, q)] * data.size
    return blocks, np.concatenate(factor) if factor else np.zeros(0)


def noise_levels(errors, blocks, n_free):
    """The relative noise level of each block, ``{(kind, quantity): sigma}``: the root mean
    square of its relative ``errors`` with the degrees of freedom of ``n_free`` fitted
    parameters shared among the blocks by their sizes."""
    blocks = np.array([f"{k}\0{q}" for k, q in blocks])
    ok = np.isfinite(errors)
    m = int(ok.sum())
    out = {}
    for b in dict.fromkeys(blocks[ok]):
        e = errors[ok & (blocks == b)]
        dof = max(e.size - n_free * e.size / max(m, 1), 1.0)
        out[tuple(b.split("\0"))] = float(np.sqrt(np.sum(e ** 2) / dof))
    return out


def noise_for(noise, kind, quantity):
    """``(sigma, where it came from)`` for ``quantity`` in a test of ``kind``: the fitted
    kind's own level, else the largest of the same quantity among the fitted kinds, else
    the largest of a fitted quantity of the same family (the stresses ``q`` and ``p``, or
    the strains and void ratio: relative levels compare within a family, whose scales are
    alike), else the largest of any."""
    if (kind, quantity) in noise:
        return noise[(kind, quantity)], f"fitted {kind} {quantity}"
    family = quantity in STRESS_LIKE
    for label, pick in (("", lambda q: q == quantity), (" of its family", lambda q: (q in STRESS_LIKE) == family),
                        (" of any quantity", lambda q: True)):
        near = {(k, q): s for (k, q), s in noise.items() if pick(q)}
        if near:
            (k, q), s = max(near.items(), key=lambda kv: kv[1])
            return s, f"not fitted: the largest fitted level{label} ({k} {q})"
    raise ValueError("no fitted noise level to borrow")


def prior_curvature(space, theta):
    """The curvature ``-d^2 log p / d theta^2`` of the prior in the fit's coordinates: ``2 s
    (1 - s)`` (``s = sigmoid(theta)``) on a bounded parameter, 0 on a log-uniform one."""
    theta = np.asarray(theta, dtype=float)
    s = 1.0 / (1.0 + np.exp(-np.clip(theta, -30.0, 30.0)))
    return np.where(np.asarray(space.bounded), 2.0 * s * (1.0 - s), 0.0)


def gaussian(J, errors_factor, sigma, curvature):
    """The Laplace covariance in ``theta``: the inverse of ``J_e^T diag(1/sigma^2) J_e +
    diag(curvature)`` (``J_e``: the relative errors' Jacobian, the residual Jacobian ``J``
    times ``errors_factor`` per row; rows with no factor or no sigma left out), through
    its eigen-decomposition (eigenvalues floored at ``1e-12`` of the largest: a direction
    the data and the prior both leave open stays wide, not infinite).

    Returns:
        ``(covariance, root)`` with ``root @ root.T == covariance`` (its Cholesky factor,
        so that the samples of one seed are the same on every machine).
    """
    ok = np.isfinite(errors_factor) & np.isfinite(sigma) & (sigma > 0)
    A = J[ok] * (errors_factor[ok] / sigma[ok])[:, None]
    H = A.T @ A + np.diag(curvature)
    lam, V = np.linalg.eigh(0.5 * (H + H.T))
    lam = np.maximum(lam, 1e-12 * max(float(lam.max()), 1e-300))
    cov = (V / lam[None, :]) @ V.T
    cov = 0.5 * (cov + cov.T)
    try:  # the Cholesky factor: unique, where the eigenvectors' signs are not
        root = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        root = V / np.sqrt(lam)[None, :]
    return cov, root


def laplace_gaussian(space, theta, r, J_theta, groups):
    """The Laplace level's pieces at the optimum ``theta`` (residuals ``r`` and their
    Jacobian ``J_theta`` there, on the fit's ``groups``): ``(noise, covariance, root)``,
    the noise levels ``{(kind, quantity): sigma}`` and the Gaussian in ``theta``."""
    r, J = np.asarray(r, dtype=float), np.asarray(J_theta, dtype=float)
    blocks, factor = residual_blocks(groups)
    noise = noise_levels(r * factor, blocks, len(space.names))
    sigma = np.array([noise.get(b, np.nan) for b in blocks])
    cov, root = gaussian(J, factor, sigma, prior_curvature(space, theta))
    return noise, cov, root


def laplace(law, base, space, theta, r, J_theta, groups, fitted, predicted, options, samples=200, seed=0):
    """The Laplace level of a fit at its optimum ``theta`` (residuals ``r`` and their
    Jacobian ``J_theta`` there, on the fit's ``groups``): noise levels, the Gaussian,
    its samples, and their bands and coverage on the ``fitted`` and ``predicted`` tests.

    Returns:
        ``{"method", "parameters": {name: {"mean", "sd", "q05", "q95"}}, "noise": {kind:
        {quantity: {"sigma", "from"}}}, "coverage": {test id: fraction}, "samples",
        "failed_samples", "seconds", "bands": {test id: {"x", quantity: {"model",
        "predictive"} (each [lo, hi] per point), "data"}}}``.
    """
    t0 = time.perf_counter()
    noise, cov, root = laplace_gaussian(space, theta, r, J_theta, groups)
    rng = np.random.default_rng(seed)
    thetas = np.asarray(theta, dtype=float)[None, :] + rng.standard_normal((samples, len(space.names))) @ root.T
    phys = np.asarray([np.asarray(space.to_phys_vector(th)) for th in thetas])
    out = {"method": "laplace", "covariance_theta": cov.tolist()}
    return posterior(out, law, base, space, phys, noise, fitted, predicted, options, rng, t0)


def posterior(out, law, base, space, phys, noise, fitted, predicted, options, rng, t0):
    """``out`` completed from posterior samples ``phys`` (samples x free parameters, in
    physical units) and noise levels: each parameter's summary, the noise levels (with
    the borrowed ones of kinds never fitted), the bands and coverage of the admissible
    samples, the count of those left out, and the seconds since ``t0``."""
    admissible = []
    for row in phys:
        params = dict(base, **{k: float(v) for k, v in zip(space.names, row)})
        try:
            law.check_param_values(params)
        except ValueError:
            continue
        admissible.append(params)
    out = dict(out, samples=len(phys))
    out["parameters"] = {k: dict(summary(phys[:, i]), **out.get("parameters", {}).get(k, {}))
                         for i, k in enumerate(space.names)}
    out["noise"] = {}
    for (kind, q), s in noise.items():
        out["noise"].setdefault(kind, {})[q] = {"sigma": s, "from": f"fitted {kind} {q}"}
    bands, coverage, failed = run_bands(law, admissible, list(fitted) + list(predicted), noise, options, rng)
    for kind, qs in bands.pop("_noise").items():
        for q, (s, where) in qs.items():
            out["noise"].setdefault(kind, {}).setdefault(q, {"sigma": s, "from": where})
    out.update(coverage=coverage, bands=bands, failed_samples=len(phys) - len(admissible) + failed,
               seconds=time.perf_counter() - t0)
    return out


def summary(values):
    """A sample's mean, sd and 5 % and 95 % quantiles."""
    values = np.asarray(values, dtype=float)
    return {"mean": float(np.mean(values)), "sd": float(np.std(values, ddof=1)) if values.size > 1 else float("nan"),
            "q05": float(np.quantile(values, BAND[0])), "q95": float(np.quantile(values, BAND[1]))}


def warm_up_bands(law, params, tests, options, samples):
    """Compile the programs that :func:`run_bands` runs for ``samples`` parameter sets over
    ``tests``, by one call of each with ``params`` (a fit starts this beside its own
    compilation, so that its bands compile nothing)."""
    per_call = chunk_rows(SETS_PER_CALL, samples)
    for g in prepare_tests(tests, SCORE_POINTS):
        group_model_values_of_each(law, [params] * per_call, g, options)


def run_bands(law, samples, tests, noise, options, rng):
    """Each parameter set of ``samples`` over ``tests`` at the scoring points (vmapped over
    the samples: one compiled program per group, :func:`group_model_values_of_each`); the
    bands, each test's coverage and the number of samples whose runs failed (a non-finite
    value: left out of the bands)."""
    bands, coverage, used_noise, failed = {}, {}, {}, set()
    if not samples or not tests:
        return dict(bands, _noise=used_noise), coverage, 0
    for g in prepare_tests(tests, SCORE_POINTS):
        values, _ = group_model_values_of_each(law, samples, g, options)
        x = np.asarray(g.x)
        inside = {t.id: [] for t in g.tests}
        for q in g.data:
            data = np.asarray(g.data[q])
            model = values[q]  # samples x tests x points
            bad = ~np.all(np.isfinite(model), axis=(1, 2))
            failed.update(np.flatnonzero(bad).tolist())
            model = model[~bad]
            s, where = noise_for(noise, g.kind, q)
            used_noise.setdefault(g.kind, {})[q] = (s, where)
            scale = residual_scale(q, data)
            noisy = model + s * scale[None, :, None] * rng.standard_normal(model.shape)
            lo_m, hi_m = np.quantile(model, BAND, axis=0) if model.size else (np.full_like(data, np.nan),) * 2
            lo_p, hi_p = np.quantile(noisy, BAND, axis=0) if model.size else (np.full_like(data, np.nan),) * 2
            for i, t in enumerate(g.tests):
                b = bands.setdefault(t.id, {"x": x[i].tolist(), "data": {}})
                b[q] = {"model": [lo_m[i].tolist(), hi_m[i].tolist()],
                        "predictive": [lo_p[i].tolist(), hi_p[i].tolist()]}
                b["data"][q] = data[i].tolist()
                inside[t.id].append((lo_p[i] <= data[i]) & (data[i] <= hi_p[i]))
        for t in g.tests:
            coverage[t.id] = float(np.mean(np.concatenate(inside[t.id])))
    return dict(bands, _noise=used_noise), coverage, len(failed)
