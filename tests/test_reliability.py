"""Reliability and packaging: inputs users meet, the installed package, status
codes, interrupted calibrations."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

import granjax as gj
from granjax.calibration import _job as job
from granjax.calibration import _demo as demo
from granjax.calibration import _recipe as recipe
from granjax._status import ConfigError
from granjax.calibration._recipe import Comparison

HEADER = "eps1,epsv,q,p,e"


def _drained_rows(eps1=None, e=0.7):
    eps1 = np.linspace(0.0, 0.1, 20) if eps1 is None else eps1
    q = 300 * (1 - np.exp(-np.asarray(eps1) / 0.01))
    return [f"{float(a)!r},{0.01 * float(a)!r},{float(b)!r},{100 + float(b) / 3!r},{float(e)!r}"
            for a, b in zip(eps1, q)]


def _write(path, rows, header=HEADER, bom=False):
    path.write_text(("\ufeff" if bom else "") + "\n".join([header] + rows) + "\n", encoding="utf-8")
    return path


def test_csv_with_a_byte_order_mark_reads_like_without(tmp_path):
    plain = gj.read_csv_tests(_write(tmp_path / "a.csv", _drained_rows()), "drained")[0]
    bom = gj.read_csv_tests(_write(tmp_path / "b.csv", _drained_rows(), bom=True), "drained")[0]
    for name in plain.data:
        np.testing.assert_array_equal(plain.data[name], bom.data[name])


def test_meta_file_with_a_byte_order_mark(tmp_path):
    from granjax.calibration._labdata import read_meta

    (tmp_path / "meta.csv").write_text("\ufefftest_id,p0_kPa,e0\nT1,100,0.7\n", encoding="utf-8")
    assert read_meta(tmp_path / "meta.csv")["T1"]["e0"] == "0.7"


def test_a_test_whose_control_never_moves_is_refused_by_name(tmp_path):
    path = _write(tmp_path / "flat.csv", _drained_rows(eps1=np.zeros(20)))
    with pytest.raises(ConfigError, match=r"test 'flat'.*'eps1' has no range"):
        gj.read_csv_tests(path, "drained")


def test_too_few_distinct_control_values_are_refused(tmp_path):
    path = _write(tmp_path / "two.csv", _drained_rows(eps1=np.array([0.0, 0.0, 0.05, 0.05, 0.05])))
    with pytest.raises(ConfigError, match="distinct values"):
        gj.read_csv_tests(path, "drained")


def test_implausible_void_ratio_is_an_error_naming_the_line(tmp_path):
    rows = _drained_rows()
    cells = rows[6].split(",")
    cells[4] = "7.5"
    rows[6] = ",".join(cells)
    path = _write(tmp_path / "e.csv", rows)
    with pytest.raises(ConfigError, match=r"e\.csv:8: void ratio e = 7\.5 is outside the plausible range"):
        gj.read_csv_tests(path, "drained")
    # an unusual soil: the range is widened explicitly
    got = gj.read_csv_tests(path, "drained", e_range=(0.2, 8.0))[0]
    assert got.data["e"][6] == 7.5


def test_e_range_in_a_calibration_config(tmp_path):
    rows = _drained_rows(e=3.1)
    _write(tmp_path / "peat.csv", rows)
    spec = {"format": "csv", "path": "peat.csv", "kind": "drained"}
    with pytest.raises(ConfigError, match="outside the plausible range"):
        recipe.load_tests([spec], tmp_path)
    assert recipe.load_tests([dict(spec, e_range=[0.5, 5.0])], tmp_path)[0].e0 == 3.1
    with pytest.raises(ConfigError, match=r"data\[0\]\.e_range"):
        recipe.load_tests([dict(spec, e_range=[5.0, 0.5])], tmp_path)


def test_demo_data_come_from_the_package_or_are_generated_into_the_output(tmp_path, monkeypatch):
    """In a wheel the demo data ship as granjax/_demo; in a checkout they are read from
    calibration/demo; with neither, they are generated into the output folder. Nothing is
    written next to the code."""
    assert demo.demo_dir() in (demo.SHIPPED_DEMO, recipe.CALIBRATION_DIR / "demo")
    monkeypatch.setattr(demo, "SHIPPED_DEMO", tmp_path / "none")
    monkeypatch.setattr(demo, "CALIBRATION_DIR", tmp_path / "nothing")
    assert demo.demo_dir() is None
    calls = []
    monkeypatch.setattr(demo, "generate_demo", lambda folder, seed=0: calls.append(folder) or _fake_demo(folder))
    cfg = demo.demo_recipe(out=tmp_path / "report")
    assert calls == [tmp_path / "report" / "demo-data"]
    assert {t.id for t in cfg.data} == {"D1"}


def _fake_demo(folder):
    folder.mkdir(parents=True)
    rows = "\n".join(f"D1,{r}" for r in _drained_rows())
    (folder / "demo_drained.csv").write_text("test_id," + HEADER + "\n" + rows + "\n")
    rows = "\n".join(f"U1,{r}" for r in _drained_rows())
    (folder / "demo_undrained.csv").write_text("test_id," + HEADER + "\n" + rows + "\n")
    return folder


def test_version_comes_from_the_package_metadata():
    from importlib.metadata import version

    assert gj.__version__ == version("granjax")


def test_importing_granjax_leaves_the_matplotlib_backend_alone():
    code = ("import matplotlib; matplotlib.use('svg'); import granjax, granjax._plot; "
            "print(matplotlib.get_backend())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "svg"


def test_status_codes_are_one_documented_enumeration():
    assert gj.Status.OK == 0 and gj.Status(4) is gj.Status.LEFT_DOMAIN
    for s in gj.Status:
        assert s.message and s.name in gj.Status.describe(int(s))
    from granjax.driver._phase import _BIFURCATED, _SWITCHED

    internal = {_BIFURCATED, _SWITCHED}
    assert not internal & {int(s) for s in gj.Status}  # internal markers stay off the public surface
    assert "unknown status" in gj.Status.describe(99)


def test_a_failed_stage_reports_the_status_by_name():
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.05", t_max=3.0))
    tr = gj.simulate(gj.EvesqueIsotropic(), gj.EvesqueIsotropic().default_params(), prog,
                     gj.initial_state(p=100.0, e=0.7))
    assert int(tr.status[0]) == gj.Status.T_MAX
    with pytest.raises(gj.SimulationError, match="T_MAX: the stop condition was not met") as info:
        gj.check(tr, prog)
    assert info.value.status == gj.Status.T_MAX


def test_a_stage_that_reaches_its_time_limit_ends_there():
    """The time limit is an event in the phase's own time (diffrax integrates from 0 to a
    constant end, granjax/driver/_phase.py): a later stage that never meets its stop
    condition ends at its start plus ``t_max``, to the event tolerance."""
    law = gj.EvesqueIsotropic()
    prog = gj.program(gj.isotropic(2.0, "p >= 150"), gj.drained_triaxial(1e-3, "eps1 >= 0.05", t_max=3.0))
    tr = gj.simulate(law, law.default_params(), prog, gj.initial_state(p=100.0, e=0.7))
    assert [int(s) for s in tr.status] == [gj.Status.OK, gj.Status.T_MAX]
    t_end = np.asarray(tr.t_end)
    assert t_end[0] == pytest.approx(25.0, rel=1e-9)  # (150 - 100) / 2
    assert t_end[1] - t_end[0] == pytest.approx(3.0, rel=1e-10)
    assert float(np.asarray(tr.t)[np.asarray(tr.valid)][-1]) == t_end[1]


# --- stop criteria and an interrupted calibration ---------------------------------------------
def _quadratic(target):
    import jax.numpy as jnp

    A = jnp.array([[1.0, 0.0], [0.3, 2.0], [0.0, 1.0]])

    def r_and_J(th):
        return A @ th - target, A

    return r_and_J


def test_levenberg_marquardt_reports_why_it_stopped():
    import jax.numpy as jnp

    from granjax.calibration._optimise import STOP_REASONS, levenberg_marquardt

    r_and_J = _quadratic(jnp.array([1.0, 2.0, 3.5]))  # inconsistent: a nonzero minimum
    th, loss, hist, _, reason = levenberg_marquardt(r_and_J, jnp.zeros(2), max_iter=100)
    assert reason in ("ftol", "gtol", "xtol") and reason in STOP_REASONS
    assert len(hist) < 30
    g = np.asarray(r_and_J(th)[1]).T @ np.asarray(r_and_J(th)[0])
    assert np.max(np.abs(g)) < 1e-5
    _, _, hist, _, reason = levenberg_marquardt(r_and_J, jnp.zeros(2), max_iter=1)
    assert reason == "max_iter" and len(hist) == 2
    _, _, _, _, reason = levenberg_marquardt(r_and_J, th, max_iter=50, gtol=1e-3)
    assert reason == "gtol"  # already stationary: no step taken


def test_levenberg_marquardt_damps_until_a_step_descends():
    """A Gauss-Newton step that overshoots by far, with a small damping: LM must raise the
    damping until it descends, not stop on ``no_improvement`` far from the minimum (the
    fixed twelve tries of lambda x 4 from 1e-12 stopped here at theta = 0.1, |g| = 0.03,
    as they stopped a Cam-clay fit of KFS at a relative gradient of 6 %)."""
    import jax.numpy as jnp

    from granjax.calibration._optimise import levenberg_marquardt

    def r_and_J(th):  # r = theta^3 - 1: the Gauss-Newton step from 0.1 is +33
        return jnp.array([th[0] ** 3 - 1.0]), jnp.array([[3.0 * th[0] ** 2]])

    th, loss, hist, _, reason = levenberg_marquardt(r_and_J, jnp.array([0.1]), lam0=1e-12, max_iter=200)
    assert float(th[0]) == pytest.approx(1.0, abs=1e-6) and loss < 1e-12
    assert reason != "max_iter" and len(hist) < 30

    def nan_J(th):  # a NaN in the Jacobian: no damping gives a finite step, LM stops
        return jnp.array([th[0] ** 3 - 1.0]), jnp.array([[jnp.nan]])

    _, _, _, _, reason = levenberg_marquardt(nan_J, jnp.array([0.1]), lam0=1e-12)
    assert reason == "no_improvement"


def test_levenberg_marquardt_holds_a_parameter_no_residual_depends_on():
    """A parameter whose Jacobian column is round-off (1e-14 of the other's) is held at its
    start: the Marquardt scaling's floor on diag(J^T J) once let round-off move it (here to
    0.32), and a fit's predictions then depended on round-off."""
    import jax.numpy as jnp

    from granjax.calibration._optimise import levenberg_marquardt, not_informed

    def r_and_J(th):  # theta[1] enters at 1e-14: below round-off of the residuals' scale
        J = jnp.array([[1.0, 1e-14], [2.0, 0.0]])
        return jnp.array([th[0] - 2.0 + 1e-14 * th[1], 2.0 * th[0] - 4.0]), J

    th, loss, hist, _, reason = levenberg_marquardt(r_and_J, jnp.array([0.0, 0.3]), max_iter=50)
    assert float(th[0]) == pytest.approx(2.0, abs=1e-8) and loss < 1e-12
    assert float(th[1]) == 0.3
    assert not_informed(np.array([[1.0, 1e-14, 1e-7], [2.0, 0.0, 0.0]])).tolist() == [False, True, False]
    assert not_informed(np.array([[1.0, np.nan]])).tolist() == [False, False]  # a NaN is not "negligible"
    assert not_informed(np.zeros((2, 2))).tolist() == [True, True]


def test_calibration_checkpoints_and_resumes(tmp_path):
    """Each accepted step is written to progress.json; --resume continues from it, and a
    checkpoint of another calibration is refused."""
    law = gj.EvesqueIsotropic()
    true = dict(law.default_params(), M=2.2)
    tests = []
    for p0, e0 in ((100.0, 0.7), (200.0, 0.75)):
        prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.08"))
        c = gj.check(gj.simulate(law, true, prog, gj.initial_state(p=p0, e=e0))).columns()
        tests.append(gj.LabTest(id=f"T{int(p0)}", kind="drained", p0=p0, e0=e0,
                                data={k: np.asarray(c[k]) for k in ("eps1", "epsv", "q", "p")}))
    settings = gj.FitSettings(free=("M",), n_points=20, max_iter=2)
    cfg = gj.Recipe(law=law, params=dict(law.default_params()), start_from={}, fit=settings, data=tuple(tests),
                    compare=Comparison(laws=()), source="<test>")
    res1, _ = job.run(cfg, tmp_path, log=None)
    prog1 = json.loads((tmp_path / "progress.json").read_text())
    assert prog1["params"]["M"] == pytest.approx(res1.params["M"]) and len(prog1["history"]) == 3
    res2, doc = job.run(dataclasses.replace(cfg, fit=settings.replace(max_iter=30)), tmp_path, log=None, resume=True)
    assert res2.history[:3] == pytest.approx(prog1["history"])  # continued, not restarted
    assert res2.params["M"] == pytest.approx(2.2, rel=1e-5)
    assert doc["convergence"]["converged"] and doc["convergence"]["stop_reason"] != "max_iter"
    with pytest.raises(ConfigError, match="belongs to another calibration"):
        job.run(dataclasses.replace(cfg, fit=settings.replace(free=("M", "E_ref"))), tmp_path, log=None, resume=True)


def test_standard_errors_hold_a_parameter_on_its_bound():
    """A parameter on its bound has no standard error (NaN), and the others' are those of
    the fit with it held: before, the saturated bounded map (dphi/dtheta = 0) put a
    non-finite column into J and every standard error came out NaN (the hyperbolic
    stiffness fit of KFS with n on its bound 1)."""
    from granjax.calibration._fit import standard_errors

    rng = np.random.default_rng(3)
    J = rng.standard_normal((50, 3))
    ssr = 2.5
    held = J.copy()
    held[:, 1] = np.nan  # r / (dphi/dtheta) with dphi/dtheta = 0
    se, corr = standard_errors(held, ssr, [False, True, False])
    Jk = J[:, [0, 2]]
    cov = ssr / (50 - 2) * np.linalg.inv(Jk.T @ Jk)
    np.testing.assert_allclose(se[[0, 2]], np.sqrt(np.diag(cov)), rtol=1e-12)
    assert np.isnan(se[1]) and np.isnan(corr[1]).all() and corr[0, 0] == pytest.approx(1.0)
    se_all, _ = standard_errors(J, ssr, [False] * 3)  # nothing held: the full inverse
    np.testing.assert_allclose(se_all, np.sqrt(np.diag(ssr / 47 * np.linalg.inv(J.T @ J))), rtol=1e-12)
