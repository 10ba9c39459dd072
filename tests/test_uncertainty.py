"""The uncertainty of a fit at the Laplace level: the Gaussian against the closed form of a
linear model, the prior's curvature against finite differences, the noise level of
synthetic data with a known noise recovered, and the bands of a perfectly specified case
covering about 90 % of held-out measured points."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pytest

import granjax as gj
from granjax.calibration import _fit as cal
from granjax.calibration import _uncertainty as unc
from granjax.calibration._labtest import LabTest
from granjax.calibration._space import Space

from _once import once_asked


def test_the_gaussian_of_a_linear_model_is_its_closed_form_posterior():
    """For residuals linear in theta, with Gaussian noise of known levels per block and a
    Gaussian prior of precision ``c``, the posterior is Gaussian with precision
    ``J^T diag(f^2 / sigma^2) J + diag(c)``: the function's covariance is its inverse, and
    samples drawn with its root have that covariance."""
    rng = np.random.default_rng(0)
    J = rng.standard_normal((120, 3)) @ np.diag([1.0, 10.0, 0.1])
    factor = rng.uniform(0.5, 2.0, 120)
    factor[:5] = np.nan  # points a weight of 0 leaves out
    sigma = np.where(np.arange(120) < 60, 0.02, 0.05)
    c = np.array([0.0, 0.3, 1.0])
    cov, root = unc.gaussian(J, factor, sigma, c)
    ok = np.isfinite(factor)
    precision = (J[ok] * (factor[ok] / sigma[ok])[:, None]).T @ (J[ok] * (factor[ok] / sigma[ok])[:, None]) + np.diag(c)
    assert np.allclose(cov, np.linalg.inv(precision), rtol=1e-10, atol=0)
    assert np.allclose(root @ root.T, cov, rtol=1e-10, atol=0)
    z = rng.standard_normal((200_000, 3)) @ root.T
    assert np.allclose(np.cov(z.T), cov, rtol=0.02, atol=0.02 * np.sqrt(np.outer(np.diag(cov), np.diag(cov))))
    assert np.allclose(z.mean(axis=0), 0.0, atol=4 * np.sqrt(np.diag(cov) / z.shape[0]))


def test_the_prior_curvature_is_the_second_derivative_of_the_bounds_log_density():
    """Uniform on the bounds in the physical parameter: in theta the density is the map's
    derivative, ``log p = log s + log(1 - s) + const``; log-uniform (``exp``) is flat."""
    space = Space(("M", "E_ref"), {"M": (1.0, 3.0), "E_ref": None})
    h = 1e-3
    for t in (-3.0, -0.5, 0.0, 1.2, 4.0):
        def logp(x):
            s = 1.0 / (1.0 + np.exp(-x))
            return np.log(s) + np.log1p(-s)

        fd = -(logp(t + h) - 2 * logp(t) + logp(t - h)) / h ** 2
        got = unc.prior_curvature(space, np.array([t, t]))
        assert got[0] == pytest.approx(fd, rel=1e-4) and got[1] == 0.0


def test_noise_for_a_kind_never_fitted_is_borrowed_and_named():
    noise = {("drained", "q"): 0.02, ("drained", "epsv"): 0.04, ("oedometric", "e"): 0.01}
    assert unc.noise_for(noise, "drained", "q") == (0.02, "fitted drained q")
    s, where = unc.noise_for(noise, "undrained", "q")
    assert s == 0.02 and where == "not fitted: the largest fitted level (drained q)"
    s, where = unc.noise_for(noise, "undrained", "p")  # a stress: from the stresses, not epsv's larger level
    assert s == 0.02 and where == "not fitted: the largest fitted level of its family (drained q)"
    s, where = unc.noise_for({("oedometric", "e"): 0.01}, "undrained", "p")
    assert s == 0.01 and where == "not fitted: the largest fitted level of any quantity (oedometric e)"


TRUE = dict(gj.EvesqueIsotropic().default_params(), M=2.3, E_ref=25_000.0, n=0.8, Gamma=1.97, lam=0.032, k_p=3.3)
#: the relative noise of each quantity: different, so that a level given to the wrong
#: quantity shows
NOISE = {"q": 0.02, "epsv": 0.008}


def _tests(cases, seed, prefix):
    """Drained tests at ``cases`` with relative noise NOISE of the residuals' scales."""
    law = gj.EvesqueIsotropic()
    rng = np.random.default_rng(seed)
    runs = []
    for p0, e0 in cases:
        prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.2"))
        runs.append(gj.check(gj.simulate(law, TRUE, prog, gj.initial_state(p=p0, e=e0), cal.FIT_OPTIONS)).columns())
    ev_range = max(np.ptp(c["epsv"]) for c in runs)
    out = []
    for i, ((p0, e0), c) in enumerate(zip(cases, runs)):
        data = {"eps1": c["eps1"], "p": c["p"], "e": c["e"],
                "q": c["q"] + NOISE["q"] * np.max(c["q"]) * rng.standard_normal(len(c["q"])),
                "epsv": c["epsv"] + NOISE["epsv"] * ev_range * rng.standard_normal(len(c["q"]))}
        out.append(LabTest(id=f"{prefix}{i}", kind="drained", data=data, p0=p0, e0=e0))
    return out


@pytest.fixture(scope="module")
def laplace_fit():
    fitted = _tests([(50.0, 0.95), (200.0, 0.93), (100.0, 0.76), (200.0, 0.74), (400.0, 0.8)], 1, "F")
    held_out = _tests([(80.0, 0.9), (300.0, 0.78), (150.0, 0.85)], 2, "H")
    settings = gj.FitSettings(free=("M", "E_ref", "k_p"), n_points=40, uncertainty="laplace", samples=300)
    start = dict(TRUE, M=2.0, E_ref=20_000.0, k_p=3.0)
    with once_asked() as asked:
        res = gj.fit(gj.EvesqueIsotropic(), fitted, settings, start=start, predict=held_out, log=None)
    return res, held_out, asked


def test_the_bands_programs_are_compiled_for_many_runs(laplace_fit):
    """The bands run each group's program of their own (vmapped over the samples) for
    every chunk of samples: it is not compiled for one run, while the evaluation's
    programs, which run once, are (tests/test_compile.py)."""
    *_, asked = laplace_fit
    bands = [once for name, once in asked if name == "group_values_of_each"]
    trajectories = [once for name, once in asked if name == "simulate_group"]
    assert len(bands) >= 2 and not any(bands), asked
    assert trajectories and all(trajectories), asked


def test_the_bands_runs_are_each_samples_own_run(laplace_fit):
    """The bands' program (each group's model at its points, vmapped over the samples, a
    fixed number of samples a call, the last call padded) gives what each sample's own
    run gives, in order, whatever the number of samples and of calls."""
    from granjax.calibration._programs import SCORE_POINTS, prepare_tests
    from granjax.calibration._residuals import group_model_values_compiled, group_model_values_of_each

    res, held_out, _ = laplace_fit
    law = gj.EvesqueIsotropic()
    sets = [dict(res.params, M=m, k_p=k) for m, k in ((2.1, 3.0), (2.3, 3.3), (2.5, 3.6))]
    (g,) = prepare_tests(held_out[:2], SCORE_POINTS)
    values, status = group_model_values_of_each(law, sets, g, cal.FIT_OPTIONS, per_call=2)
    assert status.shape[:2] == (3, 2) and np.all(status == 0)
    for i, params in enumerate(sets):
        own, own_status = group_model_values_compiled(law, params, g, cal.FIT_OPTIONS)
        assert np.array_equal(status[i], np.asarray(own_status))
        for q in g.data:
            assert values[q].shape == (3,) + np.asarray(own[q]).shape
            np.testing.assert_allclose(values[q][i], np.asarray(own[q]), rtol=1e-9, atol=1e-9 * np.max(np.abs(own[q])))


def test_the_noise_of_synthetic_data_is_recovered(laplace_fit):
    res, *_ = laplace_fit
    noise = res.uncertainty["noise"]["drained"]
    for q in ("q", "epsv"):
        assert noise[q]["sigma"] == pytest.approx(NOISE[q], rel=0.15), q
        assert noise[q]["from"] == f"fitted drained {q}"


def test_the_intervals_hold_the_truth(laplace_fit):
    """The truth lies well inside each parameter's posterior (a noise level per quantity:
    the single ``s^2`` of the linear standard errors would misweigh q against epsv here)."""
    res, *_ = laplace_fit
    for k, v in res.uncertainty["parameters"].items():
        assert 0 < v["sd"] < 3 * res.se[k], k
        assert abs(v["mean"] - TRUE[k]) < 4 * v["sd"], k
        assert v["q05"] < res.params[k] < v["q95"], k


def test_the_bands_of_a_perfectly_specified_case_cover_about_90_percent(laplace_fit):
    res, held_out, _ = laplace_fit
    cov = res.uncertainty["coverage"]
    assert set(cov) == {t.id for t in res.evaluation.fitted} | {t.id for t in held_out}
    held = [cov[t.id] for t in held_out]
    assert 0.8 <= np.mean(held) <= 0.97, cov
    assert 0.8 <= np.mean([cov[t.id] for t in res.evaluation.fitted]) <= 0.97, cov
    b = res.uncertainty["bands"]["H0"]
    for q in ("q", "epsv"):
        (m_lo, m_hi), (p_lo, p_hi) = (np.asarray(x) for x in b[q]["model"]), (np.asarray(x) for x in
                                                                                b[q]["predictive"])
        assert np.all(p_lo <= m_lo + 1e-12) and np.all(m_hi <= p_hi + 1e-12) and np.all(m_lo <= m_hi)
        assert len(b["x"]) == len(m_lo) == cal.SCORE_POINTS


def test_the_report_carries_the_uncertainty(laplace_fit, tmp_path):
    """fit.json's ``uncertainty`` (method, parameters with mean/sd/q05/q95, coverage,
    noise), summary.csv's coverage column, bands.csv, and the bands drawn in the figure."""
    res, held_out, _ = laplace_fit
    doc = gj.write_report(tmp_path, res, log=None)
    u = json.loads((tmp_path / "fit.json").read_text())["uncertainty"]
    assert u["method"] == "laplace" and set(u["parameters"]) == {"M", "E_ref", "k_p"}
    assert set(u["parameters"]["M"]) >= {"mean", "sd", "q05", "q95", "rhat", "ess"}
    assert u["coverage"] == pytest.approx(res.uncertainty["coverage"]) and "bands" not in u
    assert u["coverage_predicted"]["drained"] == pytest.approx(np.median([u["coverage"][t.id] for t in held_out]))
    assert doc["uncertainty"] == u
    header = (tmp_path / "summary.csv").read_text().splitlines()[0]
    assert "coverage 90 %" in header
    rows = (tmp_path / "bands.csv").read_text().splitlines()
    assert rows[0].startswith("test,quantity,control,measured,model_q05")
    assert len(rows) == 1 + 8 * 2 * cal.SCORE_POINTS
    html = (tmp_path / "report.html").read_text()
    assert "Uncertainty (laplace)" in html and "coverage of the predicted tests" in html

    from granjax.calibration._figures import tests_figure

    curves = {"main": res.evaluation.curves, "band": res.uncertainty["bands"]}
    roles = {t.id: "predicted" for t in held_out}
    fig = tests_figure(doc, "drained", list(held_out), roles, curves)
    ax = fig.axes[0]
    assert len(ax.collections) >= 2  # the two bands (fill_between), under the curves
    label = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "90 % band, model + noise" in label and "90 % band, model" in label


def test_uncertainty_settings_are_checked_and_name_their_field(tmp_path):
    with pytest.raises(ValueError, match="uncertainty = 'mcmc'"):
        gj.FitSettings(uncertainty="mcmc")
    with pytest.raises(ValueError, match="samples = 5"):
        gj.FitSettings(samples=5)
    from granjax.calibration._demo import demo_dir
    from granjax.calibration._recipe import parse_recipe

    drained = {"format": "csv", "path": str(demo_dir() / "demo_drained.csv"), "kind": "drained", "test_id": "test_id",
               "tests": ["D1"]}
    doc = {"law": {"name": "evesque"}, "fit": {"free": ["M"]}, "data": [drained], "compare": {"law": "none"}}
    r = parse_recipe(dict(doc, uncertainty={"method": "laplace", "samples": 50}), base=tmp_path)
    assert r.fit.uncertainty == "laplace" and r.fit.samples == 50
    for bad, msg in (({"method": "mcmc"}, "uncertainty.method = 'mcmc'"), ({"samples": 1}, "uncertainty.samples = 1"),
                     ({"level": 1}, "uncertainty = ")):
        with pytest.raises(gj.ConfigError, match=msg):
            parse_recipe(dict(doc, uncertainty=bad), base=tmp_path)


def test_the_residual_vector_is_in_one_order_eager_and_jitted():
    """The blocks the uncertainty assigns to the residuals are the residuals' own, whether
    the vector comes from an eager call or a compiled one (JAX orders a dict's keys when it
    flattens one: the residuals take that order everywhere)."""
    import equinox as eqx

    from granjax.calibration._programs import residual_scale
    from granjax.calibration._residuals import group_model_values
    from granjax.calibration._uncertainty import residual_blocks

    tests = _tests([(100.0, 0.8), (200.0, 0.75)], 4, "R")
    law = gj.EvesqueIsotropic()
    groups = gj.prepare_tests(tests, n_points=12)
    eager = np.asarray(gj.residuals(law, TRUE, groups))
    jitted = np.asarray(eqx.filter_jit(gj.residuals)(law, TRUE, groups))
    assert np.allclose(eager, jitted, rtol=1e-12, atol=1e-15)
    blocks, factor = residual_blocks(groups)
    g = groups[0]
    for q in ("q", "epsv"):
        mine = np.array([b == ("drained", q) for b in blocks])
        scale = residual_scale(q, np.asarray(g.data[q]))
        values = np.asarray(group_model_values(law, TRUE, g, cal.FIT_OPTIONS)[0][q])
        expected = ((values - np.asarray(g.data[q])) / scale[:, None]).ravel()
        assert np.allclose(eager[mine] * factor[mine], expected, rtol=1e-10, atol=1e-14), q


def test_nuts_samples_a_gaussian_posterior_with_its_known_mean_and_covariance():
    """The sampler's machinery (warm-up by dual averaging, vmapped chains, the mass matrix
    given) on a posterior with a closed form: a linear model's, Gaussian with mean ``m``
    and covariance ``C``; the draws' mean and covariance are those, to their Monte Carlo
    error, R-hat is near 1 and no draw diverges."""
    import jax.numpy as jnp
    from blackjax.diagnostics import effective_sample_size, potential_scale_reduction

    from granjax.calibration._nuts import _chains

    rng = np.random.default_rng(5)
    X = rng.standard_normal((50, 3)) @ np.diag([1.0, 5.0, 0.2])
    C = np.linalg.inv(X.T @ X / 0.1 ** 2)  # the posterior of y = X b + noise (sd 0.1), flat prior
    m = np.array([0.3, -1.0, 2.0])
    P = jnp.asarray(np.linalg.inv(C))

    def logdensity(z):
        d = z - jnp.asarray(m)
        return -0.5 * d @ P @ d

    z0 = jnp.asarray(m + rng.standard_normal((4, 3)) @ np.linalg.cholesky(C).T)
    pos, steps, divergent, step_sizes, _, warm_done = _chains(logdensity, jnp.asarray(C * 1.3), z0, seed=0,
                                                              warmup=100, draws=1000)
    assert warm_done == 100 and pos.shape == (4, 1000, 3)
    pos = np.asarray(pos)
    assert int(np.sum(np.asarray(divergent))) == 0 and np.all(np.asarray(step_sizes) > 0)
    assert np.all(np.asarray(potential_scale_reduction(jnp.asarray(pos))) < 1.01)
    ess = np.asarray(effective_sample_size(jnp.asarray(pos)))
    assert np.all(ess > 1000)
    draws = pos.reshape(-1, 3)
    se = np.sqrt(np.diag(C) / ess)
    assert np.all(np.abs(draws.mean(axis=0) - m) < 4 * se)
    assert np.allclose(np.cov(draws.T), C, rtol=0.15, atol=0.15 * np.sqrt(np.outer(np.diag(C), np.diag(C))))


def test_nuts_runs_in_chunks_with_the_whole_runs_keys_and_stops_on_its_budget(monkeypatch):
    """The chains run in chunks of compiled steps: other chunk lengths give the same draws
    (the keys are the whole run's), and a time budget ends the warm-up at half of it and
    the draws at all of it, after two chunks at least."""
    import jax.numpy as jnp

    from granjax.calibration import _nuts

    def logdensity(z):
        return -0.5 * jnp.sum(z * z * jnp.array([1.0, 4.0]))

    z0 = jnp.asarray(np.random.default_rng(1).standard_normal((2, 2)))
    a = _nuts._chains(logdensity, jnp.eye(2), z0, seed=3, warmup=23, draws=31)
    monkeypatch.setattr(_nuts, "CHUNK", 7)
    b = _nuts._chains(logdensity, jnp.eye(2), z0, seed=3, warmup=23, draws=31)
    np.testing.assert_allclose(a[0], b[0], rtol=1e-12, atol=1e-14)
    assert a[0].shape == (2, 31, 2) and a[5] == b[5] == 23 and a[4].shape == (2, 23)
    lines = []
    cut = _nuts._chains(logdensity, jnp.eye(2), z0, seed=3, warmup=500, draws=5000, seconds=1e-9, log=lines.append)
    assert cut[5] == 7 and cut[0].shape == (2, 14, 2)  # one chunk of warm-up, two of draws
    assert lines[0].startswith("  NUTS warm-up 7/500") and lines[-1].startswith("  NUTS draws 14/5000")


def test_nuts_warm_up_and_draws_run_in_one_program():
    """The warm-up and the draws are one compiled program (a leaf says which of them a
    chunk runs): a run with a warm-up traces the log density as often as one without, and
    its draws are those of the warm-up's step size."""
    import jax.numpy as jnp

    from granjax.calibration import _nuts

    traces = [0]

    def logdensity(z):
        traces[0] += 1  # once per trace, never per step
        return -0.5 * jnp.sum(z * z * jnp.array([1.0, 4.0]))

    z0 = jnp.asarray(np.random.default_rng(2).standard_normal((2, 2)))
    drawn = _nuts._chains(logdensity, jnp.eye(2), z0, seed=4, warmup=0, draws=12)
    alone = traces[0]
    both = _nuts._chains(logdensity, jnp.eye(2), z0, seed=4, warmup=12, draws=12)
    assert traces[0] - alone == alone, (alone, traces[0] - alone)
    assert both[5] == 12 and both[4].shape == (2, 12) and both[0].shape == (2, 12, 2)
    assert np.all(np.isfinite(both[0])) and not np.array_equal(both[3], drawn[3])  # adapted


@pytest.mark.slow
def test_nuts_on_a_fit_recovers_parameters_and_noise_and_reports_its_diagnostics():
    """NUTS through the driver on a synthetic fit: R-hat near 1, the noise levels sampled
    near the data's, the truth inside the intervals, bands and coverage as at the Laplace
    level, and the report's comparison with the Laplace level."""
    fitted = _tests([(50.0, 0.95), (200.0, 0.93), (100.0, 0.76)], 1, "F")
    held_out = _tests([(150.0, 0.85)], 2, "H")
    settings = gj.FitSettings(free=("M", "k_p"), n_points=25, uncertainty="nuts", samples=60, chains=2,
                              warmup=40, draws=200)
    res = gj.fit(gj.EvesqueIsotropic(), fitted, settings, start=dict(TRUE, M=2.0, k_p=3.0), predict=held_out,
                 log=None)
    u = res.uncertainty
    assert u["method"] == "nuts" and u["chains"] == 2 and u["draws"] == 200 and u["samples"] == 60
    for k, v in u["parameters"].items():
        assert v["rhat"] < 1.05 and v["ess"] > 50, (k, v)
        assert v["q05"] < TRUE[k] < v["q95"] or abs(v["mean"] - TRUE[k]) < 3 * v["sd"], (k, v)
    for q in ("q", "epsv"):
        assert u["noise_posterior"][f"drained {q}"]["mean"] == pytest.approx(NOISE[q], rel=0.2), q
    assert 0.6 <= u["coverage"]["H0"] <= 1.0
    doc = gj.write_report(Path(tempfile.mkdtemp()), res, log=None)
    cmp = doc["uncertainty"]["laplace_comparison"]
    assert set(cmp) == {"M", "k_p"} and all(abs(c["mean_shift_in_sd"]) < 1.0 and 0.5 < c["sd_ratio"] < 2.0
                                            for c in cmp.values())


def test_the_log_posteriors_gradient_is_its_finite_differences():
    """The sampler's gradient (forward-mode Jacobian of the residuals, the likelihood's and
    prior's derivatives written out) against central differences of the log density."""
    import jax
    import jax.numpy as jnp

    from granjax.calibration._nuts import log_posterior
    from granjax.calibration._space import Space, fit_bounds

    law = gj.EvesqueIsotropic()
    tests = _tests([(100.0, 0.8), (200.0, 0.75)], 6, "G")
    groups = gj.prepare_tests(tests, n_points=15)
    space = Space(("M", "E_ref", "k_p"), fit_bounds(law))
    logd, keys, counts = log_posterior(law, TRUE, space, groups, cal.FIT_OPTIONS)
    z = jnp.concatenate([space.to_theta(dict(TRUE, M=2.2, E_ref=24_000.0, k_p=3.1)), jnp.log(jnp.array([0.02, 0.01]))])
    g = np.asarray(jax.grad(logd)(z))
    for i in range(z.size):
        h = 1e-5
        fd = (float(logd(z.at[i].add(h))) - float(logd(z.at[i].add(-h)))) / (2 * h)
        assert g[i] == pytest.approx(fd, rel=1e-4, abs=1e-4 * max(1.0, abs(fd))), (i, g[i], fd)


def test_the_report_says_when_the_time_budget_ended_nuts():
    from granjax.calibration import _html

    u = {"method": "nuts", "draws": 400, "chains": 4, "warmup": 70, "integration_steps": 7.7, "divergences": 0,
         "samples": 200, "failed_samples": 0, "band": "5-95 %", "budget_s": 1080.0, "parameters": {}, "noise": {},
         "coverage": {}, "coverage_predicted": {}, "laplace_comparison": {}, "noise_posterior": {}}
    ended = _html._uncertainty({"uncertainty": dict(u, stopped_by_budget=True)})[0]
    assert "70 warm-up steps" in ended and "time budget of 1080 s ended the sampling" in ended
    assert "time budget" not in _html._uncertainty({"uncertainty": dict(u, stopped_by_budget=False)})[0]
