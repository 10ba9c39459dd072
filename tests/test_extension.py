"""Triaxial extension and other drained paths, read from lab files, simulated along
their own path, and scored like compression; checked against the law's closed forms."""

import numpy as np
import pytest

import granjax as gj
from granjax import calibration as cal
from granjax.calibration._labdata import held_stress, read_csv_tests
from granjax._status import ConfigError

LAW = gj.EvesqueIsotropic()
TRUE = dict(LAW.default_params(), M=2.3, E_ref=25_000.0, n=0.8, Gamma=1.97, lam=0.032, k_p=3.3)
OPTIONS = gj.Options(rtol=1e-8, atol=1e-10, n_save=401)


def _run(stages, p0=100.0, e0=0.75):
    return gj.check(gj.simulate(LAW, TRUE, gj.program(stages), gj.initial_state(p=p0, e=e0), OPTIONS)).columns()


def test_drained_extension_follows_rowe_mirrored_and_undrained_extension_ends_on_the_characteristic_line():
    """Closed forms of the law in extension (granjax/laws/_evesque.py): along drained
    extension at constant cell pressure, Rowe's energy ratio 2 s3 deps3 / (-s1 deps1) is
    1 + M at every point; an undrained extension test reaches the bifurcation and then
    follows s3/s1 = 1 + M."""
    stage = gj.drained_extension(1e-3, "eps1 <= -0.05")
    c = _run(stage)
    assert set(np.unique(c["zone"])) == {1}  # the extension loading zone throughout
    np.testing.assert_allclose(c["sig3"], 100.0, rtol=1e-12)
    for j in range(0, len(c["t"]), 40):  # the rates the driver integrates, at the states it reached
        sig = np.array([c["sig1"][j], c["sig2"][j], c["sig3"][j]])
        _, deps, _, _ = gj.response(LAW, TRUE, stage, sig, c["v"][j], None)
        ratio = 2 * sig[2] * deps[2] / (-sig[0] * deps[0])
        assert float(ratio) == pytest.approx(1 + TRUE["M"], rel=1e-9), j
    u = gj.simulate(LAW, TRUE, gj.program(gj.undrained(-1e-3, "eps1 <= -0.08")), gj.initial_state(p=100.0, e=0.75),
                    OPTIONS).columns()
    on_line = u["branch"] == 1
    assert on_line.any() and (~on_line).any()
    np.testing.assert_allclose(u["sig3"][on_line] / u["sig1"][on_line], 1 + TRUE["M"], rtol=1e-9)
    np.testing.assert_allclose(u["epsv"], 0.0, atol=1e-10)


def _lateral_loading():
    """Drained extension by lateral loading at constant axial stress, stress-driven
    (ds1 = 0, ds2 = ds3 = rate): an independent formulation of the path that the reader's
    strain-driven stage (deps1 falling, s1 held) follows."""
    S = [[1.0, 0.0, 0.0], [0.0, 1.0, -1.0], [0.0, 0.0, 1.0]]
    return gj.rows(S, np.zeros((3, 3)), [0.0, 0.0, 1.0], "q <= -150")


HYPO = gj.make_law("hypoplastic")
PATHS = {  # what a drained file holds constant -> the law and the program that make such a file
    "sig3": (LAW, TRUE, lambda: gj.drained_extension(1e-3, "eps1 <= -0.04")),
    "p": (LAW, TRUE, lambda: gj.constant_p(-1e-3, "eps1 <= -0.03")),
    # the Evesque laws admit no zone along lateral loading (docs/calibration.md); hypoplasticity does
    "sig1": (HYPO, HYPO.default_params(), _lateral_loading),
}


def _csv(path, tests):
    with path.open("w") as fh:
        fh.write("test_id,eps1,epsv,q,p,e\n")
        for tid, c in tests.items():
            for j in range(len(c["t"])):
                fh.write(f"{tid}," + ",".join(repr(float(c[k][j])) for k in ("eps1", "epsv", "q", "p", "e")) + "\n")
    return path


def test_drained_extension_files_are_read_with_their_path_and_scored_along_it(tmp_path):
    """Each drained extension file, whatever stress it holds, is read as such (its
    direction and held stress from its own columns) and simulated along that path: the
    model with the parameters that made the file reproduces it. A compression test in the
    same file keeps its own path."""
    state0 = gj.initial_state(p=100.0, e=0.75)
    made = {f"X_{held}": gj.check(gj.simulate(law, P, gj.program(make()), state0, OPTIONS)).columns()
            for held, (law, P, make) in PATHS.items()}
    made["C"] = _run(gj.drained_triaxial(1e-3, "eps1 >= 0.05"))
    tests = {t.id: t for t in read_csv_tests(_csv(tmp_path / "ext.csv", made), "drained", test_id="test_id")}
    for held in PATHS:
        assert (tests[f"X_{held}"].direction, tests[f"X_{held}"].held) == (-1, held)
    assert (tests["C"].direction, tests["C"].held) == (1, "sig3")
    fine = gj.Options(rtol=1e-8, atol=1e-10)
    got = cal.scores(LAW, TRUE, [tests[k] for k in ("X_sig3", "X_p", "C")], options=fine)
    got.update(cal.scores(HYPO, HYPO.default_params(), [tests["X_sig1"]], options=fine))
    assert set(got) == set(tests)
    for tid, d in got.items():
        assert d["status"] == ["OK"], (tid, d)
        assert d["q"]["R2"] > 0.9999, (tid, d)
        # (at constant p the isotropic Evesque law keeps epsv at zero: no R² to speak of)
        assert d["epsv"]["R2"] > 0.999 or d["epsv"]["RMSE"] < 1e-12, (tid, d)


def test_an_undrained_extension_file_is_predicted_along_its_own_path(tmp_path):
    c = _run(gj.undrained(-1e-3, "eps1 <= -0.03"))
    with (tmp_path / "u.csv").open("w") as fh:
        fh.write("eps1,q,p,e\n")
        fh.writelines(",".join(repr(float(c[k][j])) for k in ("eps1", "q", "p", "e")) + "\n" for j in range(len(c["t"])))
    (test,) = read_csv_tests(tmp_path / "u.csv", "undrained")
    assert test.direction == -1 and np.min(test.data["q"]) < -50
    got = cal.scores(LAW, TRUE, [test], options=gj.Options(rtol=1e-8, atol=1e-10))["u"]
    assert got["q"]["R2"] > 0.9999 and got["p"]["R2"] > 0.999, got


def test_a_drained_file_that_holds_no_stress_constant_is_refused_naming_its_test():
    q = np.linspace(0.0, 100.0, 10)
    with pytest.raises(ConfigError, match=r"T9.*neither the cell pressure"):
        held_stress({"q": q, "p": 100.0 + 2.0 * q}, "file.csv: test 'T9'")  # dp/dq = 2: none held


def test_a_test_that_turns_back_names_itself_and_its_direction(tmp_path):
    (tmp_path / "back.csv").write_text("eps1,epsv,q,p,e\n0,0,0,100,0.7\n-0.01,0,-30,90,0.7\n-0.02,0,-50,83.3,0.7\n"
                                       "-0.005,0,-20,93.3,0.7\n-0.03,0,-60,80,0.7\n")
    with pytest.raises(ConfigError, match=r"'back'.*falls \(extension\).*turns back"):
        read_csv_tests(tmp_path / "back.csv", "drained")
