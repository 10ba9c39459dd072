"""Calibration fits: parameter recovery (noise-free, noisy, multi-start), the KFS run, the
command line and the default job (split from test_calibration.py so that pytest-xdist
can run them beside the reader tests)."""

import json

import numpy as np
import pytest

import granjax as gj
from granjax.calibration import _fit as cal
from granjax.calibration import _demo as demo

from test_calibration import CASES, TRUE, _synthetic

@pytest.mark.slow
def test_recovers_parameters_from_noise_free_data():
    tests = _synthetic(TRUE, CASES)
    start = dict(M=2.0, E_ref=40_000.0, n=0.6, Gamma=1.92, lam=0.04, k_p=4.0)
    res = cal.fit(gj.EvesqueIsotropic(), tests, start=start, n_points=30, log=None, evaluate_tests=False)
    for k in ("M", "E_ref", "n", "Gamma", "lam", "k_p"):
        assert res.params[k] == pytest.approx(TRUE[k], rel=1e-3), (k, res.params[k])
    assert res.loss < 1e-10


@pytest.mark.slow
def test_noisy_recovery_within_two_standard_errors_and_multistart():
    """0.5 % noise, two noise draws: the errors measured in reported standard errors
    behave like standard normal draws (so the standard errors are honest), and nearly all
    of them are within two (expected: 95 %, i.e. 11 of 12)."""
    z = []
    for seed in (4, 5):
        tests = _synthetic(TRUE, CASES, noise=0.005, seed=seed)
        res = cal.fit(gj.EvesqueIsotropic(), tests, n_points=40, starts=2 if seed == 4 else 1, seed=0, log=None,
                      evaluate_tests=False)
        z += [(res.params[k] - TRUE[k]) / res.se[k] for k in res.free]
        if seed == 4:
            assert len(res.starts) == 2
            np.testing.assert_allclose(np.diag(np.asarray(res.correlation)), 1.0, atol=1e-12)
            # reproducible with the seed: the same random starts
            again = cal.fit(gj.EvesqueIsotropic(), tests, n_points=40, starts=2, seed=0, max_iter=1, log=None,
                            evaluate_tests=False)
            assert again.starts[1]["history"][0] == res.starts[1]["history"][0]
    z = np.abs(np.asarray(z))
    assert np.sum(z <= 2.0) >= 10 and np.all(z < 3.5), z
    assert 0.4 < np.sqrt(np.mean(z**2)) < 1.6, z


@pytest.mark.slow
def test_default_job_is_the_demo_calibration(tmp_path):
    from granjax._cli import main

    from _once import once_asked

    with once_asked() as asked:
        assert main(["-o", str(tmp_path)]) == 0
    assert asked and all(once for _, once in asked), asked  # the evaluation's programs run once, compiled so
    doc = json.loads((tmp_path / "fit.json").read_text())
    for k, v in demo.DEMO_TRUE.items():
        p = doc["parameters"][k]
        assert abs(p["value"] - v) <= 2 * p["se"], (k, p, v)
    assert set(doc["validation"]) == {"U1", "U2"}
    assert all(d["q"]["R2"] > 0.95 for d in doc["validation"].values())
    # from data-derived starts alone, the true parameters beside the fitted ones in the page
    assert all(doc["settings"]["start"][k]["from"].startswith("data:") for k in demo.DEMO_TRUE)
    assert "true (made the data)" in (tmp_path / "report.html").read_text()
    # the numbers the documents quote (calibration/quoted.json) are today's
    from test_docs_numbers import QUOTED, agrees

    agrees(QUOTED["demo"], doc)
