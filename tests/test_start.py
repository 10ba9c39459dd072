"""Start values from the data (granjax/calibration/_start.py): each estimator recovers
the parameter it reads from data that follow its law exactly, and a recipe takes them
for the free parameters it does not set."""

import numpy as np
import pytest

import granjax as gj
from granjax.calibration._demo import DEMO_TRUE, demo_dir
from granjax.calibration._labdata import LabTest, read_csv_tests
from granjax.calibration._recipe import parse_recipe as parse_config
from granjax.calibration._start import data_start, estimate_parameters


def _oedometer(tid, e0, law_slope, sig1_max=400.0, k0=0.5):
    """An oedometer whose first loading follows ``-d ln e / d ln p = law_slope(p)``
    exactly (``p = sig1 (1 + 2 K0)/3``), integrated finely."""
    sig1 = np.geomspace(10.0, sig1_max, 4000)
    p = sig1 * (1 + 2 * k0) / 3
    lnp = np.log(p)
    slope = law_slope(p)
    ln_e = np.log(e0) - np.concatenate([[0.0], np.cumsum(0.5 * (slope[1:] + slope[:-1]) * np.diff(lnp))])
    e = np.exp(ln_e)
    eps1 = -np.log((1 + e) / (1 + e0))
    return LabTest(id=tid, kind="oedometric", data={"sig1": sig1, "eps1": eps1, "e": e}, p0=10.0, e0=e0)


def test_the_compression_zone_and_bauers_law_are_recovered_from_oedometers():
    lam_c, n_c = 0.02, 0.35
    oe = [_oedometer("O1", 0.8, lambda p: lam_c * (p / 100.0) ** n_c)]
    law = gj.make_law("evesque_compression")
    got = data_start(law, oe, ["lam_c", "n_c"])
    assert got["lam_c"].value == pytest.approx(lam_c, rel=0.02) and got["n_c"].value == pytest.approx(n_c, rel=0.02)
    assert "oedometer" in got["n_c"].source
    hs, n = 2.0e6, 0.3
    oe = [_oedometer("O2", 0.8, lambda p: n * (3 * p / hs) ** n)]
    got = data_start(gj.make_law("hypoplastic"), oe, ["hs", "n"])
    assert got["n"].value == pytest.approx(n, rel=0.02) and got["hs"].value == pytest.approx(hs, rel=0.05)


def test_the_demo_data_give_starts_near_the_parameters_that_made_them():
    """The demo (six drained tests of documented parameters, 1 % noise): each estimate
    near the truth before any fit: the critical ratio within 5 %, the peak's density
    dependence (which compounds the errors of M and of the critical state line) within
    40 %."""
    tests = read_csv_tests(demo_dir() / "demo_drained.csv", "drained", test_id="test_id")
    got = {k: e.value for k, e in data_start(gj.EvesqueIsotropic(), tests, list(DEMO_TRUE)).items()}
    assert set(got) == set(DEMO_TRUE)
    tolerance = {"M": 0.05, "E_ref": 0.2, "n": 0.1, "Gamma": 0.03, "lam": 0.15, "k_p": 0.4}
    for k, rel in tolerance.items():
        assert got[k] == pytest.approx(DEMO_TRUE[k], rel=rel), (k, got[k])


def test_an_end_ratio_gives_rowe_m_and_the_friction_angle_alike():
    """One meaning, two laws: the same end stress ratio gives Rowe's M = r - 1 and the
    hypoplastic phi_c with sin phi = (r - 1)/(r + 1)."""
    tests = read_csv_tests(demo_dir() / "demo_drained.csv", "drained", test_id="test_id")
    found = estimate_parameters(tests)
    (_, m), (_, phi) = (v for k, v in found.items() if k.startswith(("Rowe", "critical friction")))
    r = m.value + 1
    assert np.sin(np.radians(phi.value)) == pytest.approx((r - 1) / (r + 1), rel=1e-12)


def test_a_recipe_starts_its_open_free_parameters_from_the_data(tmp_path):
    drained = {"format": "csv", "path": str(demo_dir() / "demo_drained.csv"), "kind": "drained", "test_id": "test_id"}
    base = {"law": {"name": "evesque"}, "fit": {"free": ["M", "E_ref", "n"]}, "data": [drained],
            "compare": {"law": "none"}}
    cfg = parse_config(base, base=tmp_path)
    assert cfg.start_from["M"].startswith("data: median end stress ratio")
    assert cfg.params["M"] == pytest.approx(2.3, abs=0.1)
    given = parse_config(dict(base, law={"name": "evesque", "params": {"M": 1.9}}), base=tmp_path)
    assert given.params["M"] == 1.9 and given.start_from["M"] == "recipe ([law.params])"
    assert given.start_from["E_ref"].startswith("data:")
    plain = parse_config(dict(base, fit={"free": ["M"], "start": "defaults"}), base=tmp_path)
    assert plain.params["M"] == gj.EvesqueIsotropic().default_params()["M"]
    assert plain.start_from == {"M": "the law's default"}
    with pytest.raises(gj.ConfigError, match="fit.start = 'guess'"):
        parse_config(dict(base, fit={"start": "guess"}), base=tmp_path)
