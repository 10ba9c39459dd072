"""Calibration: readers (every error path), parameter recovery, the KFS run, the CLI."""

import dataclasses
import json
import warnings
from pathlib import Path

import numpy as np
import pytest

import granjax as gj
from granjax.calibration import _fit as cal
from granjax.calibration._programs import program_for
from granjax.calibration import _job as job
from granjax.calibration import _recipe as recipe
from granjax.calibration._residuals import residual_fn
from _images import assert_is_a_figure
from granjax.calibration._labdata import DataWarning, LabTest, log_strain, read_csv_tests, read_kfs, read_kfs_dir

# --- readers -------------------------------------------------------------------------------

DRAINED_HEAD = "eps1\tepsv\teps3\tepsq\tVoid ratio\tq\tp\teta = q/p\n[%]\t[%]\t[%]\t[%]\t[%]\t[kPa]\t[kPa]\t[-]\n\n"


def _kfs_file(tmp_path, body, head=DRAINED_HEAD, name="TMD99.dat"):
    f = tmp_path / name
    f.write_text(head + body)
    return f


def _rows(n=10):
    e1 = np.linspace(0, 10, n)
    return "".join(f"{a}\t{0.1 * a}\t{-0.45 * a}\t{0.6 * a}\t{0.8 - 0.001 * a}\t{20 * a}\t{100 + 6 * a}\t{0.1}\n" for a in e1)


def test_kfs_reader_converts_units_and_strain(tmp_path):
    t = read_kfs(_kfs_file(tmp_path, _rows()))
    assert t.kind == "drained" and t.id == "TMD99" and t.p0 == 100.0 and t.e0 == 0.8
    np.testing.assert_allclose(t.data["eps1"][-1], -np.log(1 - 0.10), rtol=1e-14)  # % -> log strain
    np.testing.assert_allclose(t.data["q"][-1], 200.0)
    assert log_strain(0.5) == pytest.approx(np.log(2.0))


@pytest.mark.parametrize("body, msg", [
    ("0\t0\t0\t0\t0.8\t0\t100\t0\n1\t0.1\tabc\t0\t0.8\t10\t101\t0.1\n", "non-numeric cell 'abc'"),
    ("0\t0\t0\t0\t0.8\t0\t100\t0\n1\t0.1\t0\t0\t0.8\t10\t101\n", "7 values, expected 8"),
    ("0\t0\t0\t0\t0.8\t0\t100\t0\n1\t0.1\t0\t0\t0.8\tnan\t101\t0.1\n2\t0.2\t0\t0\t0.8\t20\t102\t0.2\n", "NaN"),
    ("0\t0\t0\t0\t0.8\t0\t100\t0\n5\t0.1\t0\t0\t0.8\t10\t101\t0.1\n1\t0.2\t0\t0\t0.8\t20\t102\t0.2\n", "not monotonic"),
    ("0\t0\t0\t0\t0.8\t0\t100\t0\n", "only 1 data rows"),
])
def test_kfs_reader_errors(tmp_path, body, msg):
    with pytest.raises(gj.ConfigError, match=msg):
        read_kfs(_kfs_file(tmp_path, body))


def test_kfs_reader_errors_on_headers_and_files(tmp_path):
    with pytest.raises(gj.ConfigError, match="file not found"):
        read_kfs(tmp_path / "missing.dat")
    with pytest.raises(gj.ConfigError, match="not a KFS"):
        read_kfs(_kfs_file(tmp_path, "1\t2\n3\t4\n", head="a\tb\n[-]\t[-]\n\n"))
    bad_units = DRAINED_HEAD.replace("[kPa]\t[kPa]", "[atm]\t[kPa]")
    with pytest.raises(gj.ConfigError, match="unknown unit .atm."):
        read_kfs(_kfs_file(tmp_path, _rows(), head=bad_units))
    und = "eps1 u sigma3 sigma3' sigma1 sigma1' p q\n[%] [kPa] [kPa] [kPa] [kPa] [kPa] [kPa] [kPa]\n\n"
    with pytest.raises(gj.ConfigError, match="no void ratio"):
        read_kfs(_kfs_file(tmp_path, "0 200 300 100 300 100 100 0\n1 210 300 90 400 190 123 100\n2 220 300 80 420 200 120 120\n",
                           head=und, name="TMU99.dat"))
    with pytest.raises(gj.ConfigError, match="KFS data folder not found"):
        read_kfs_dir(tmp_path / "nowhere")


def test_kfs_reader_warnings(tmp_path):
    # a tiny backward step is logger noise: dropped with a warning; a silly e is an error
    # naming the line, unless e_range widens the range
    body = _rows(6) + "10.01\t1\t-4.5\t6\t0.79\t200\t160\t1.2\n10.005\t1\t-4.5\t6\t0.79\t201\t160\t1.2\n10.02\t1\t-4.5\t6\t0.79\t202\t160\t1.2\n"
    with pytest.warns(DataWarning, match="steps back"):
        t = read_kfs(_kfs_file(tmp_path, body))
    assert np.all(np.diff(t.data["eps1"]) >= 0)
    silly = _kfs_file(tmp_path, _rows().replace("\t0.8", "\t3.1"))
    with pytest.raises(gj.ConfigError, match=r"TMD99\.dat:\d+: void ratio e = 3\.1 is outside the plausible range"):
        read_kfs(silly)
    assert read_kfs(silly, e_range=(0.2, 4.0)).e0 == 3.1
    headless = "** eps1 epsv eps3 epsq Porenzahl q p eta\n\n"
    with pytest.warns(DataWarning, match="no units line"):
        t = read_kfs(_kfs_file(tmp_path, _rows(), head=headless))
    assert t.data["eps1"][-1] == pytest.approx(-np.log(0.9))


def test_csv_reader_column_map_units_sign_and_ids(tmp_path):
    f = tmp_path / "lab.csv"
    lines = ["id,ax,vol,dev,mean,void"]
    for tid, p0 in (("A", 0.1), ("B", 0.2)):
        for a in range(5):
            lines.append(f"{tid},{-a},{-0.1 * a},{-(0.05 * a)},{-(p0 + 0.05 * a / 3)},0.8")
    f.write_text("\n".join(lines) + "\n")
    tests = read_csv_tests(f, "drained", columns={"eps1": "ax", "epsv": "vol", "q": "dev", "p": "mean", "e": "void"},
                           units={"eps1": "%", "epsv": "%", "q": "MPa", "p": "MPa"}, sign=-1, strain="engineering",
                           test_id="id")
    assert [t.id for t in tests] == ["A", "B"]
    assert tests[1].p0 == pytest.approx(200.0)
    assert tests[0].data["q"][-1] == pytest.approx(200.0)
    assert tests[0].data["eps1"][-1] == pytest.approx(-np.log(1 - 0.04))


@pytest.mark.parametrize("text, kw, msg", [
    ("eps1,q,p\n0,0,100\n", {}, "missing column for 'epsv'"),
    ("eps1,epsv,q,p,e\n0,0,0,100,0.8\n0.1,x,1,101,0.8\n", {}, "non-numeric cell 'x'"),
    ("eps1,epsv,q,p,e\n0,0,0,100,0.8\n0.1,nan,1,101,0.8\n", {}, "NaN in column 'epsv'"),
    ("eps1,epsv,q,p,e\n0,0,0,100,0.8\n0.1,0,1,101,0.8\n0.2,0,2,102,0.8\n", {"units": {"q": "atm"}}, "unknown unit"),
    ("eps1,epsv,q,p,e\n0,0,0,100,0.8\n0.1,0,1,101,0.8\n0.2,0,2,102,0.8\n", {"units": {"q": "%"}}, "a strain unit for a stress"),
    ("eps1,epsv,q,p\n0,0,0,100\n0.1,0,1,101\n0.2,0,2,102\n", {}, "no initial void ratio"),
    ("eps1,epsv,q,p,e\n0,0,0,100,0.8\n0.1,0,1,101,0.8\n0.2,0,2,102,0.8\n", {"test_id": "test"}, "missing test-id column"),
    ("eps1,epsv,q,p,e\n", {}, "no data rows"),
    ("eps1,epsv,q,p,e\n0,0,0,100,0.8\n0.1,0,1\n", {}, "3 cells"),
])
def test_csv_reader_errors(tmp_path, text, kw, msg):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(gj.ConfigError, match=msg):
        read_csv_tests(f, "drained", **kw)


def test_csv_reader_bad_kind_and_strain(tmp_path):
    f = tmp_path / "x.csv"
    f.write_text("eps1,epsv,q,p,e\n0,0,0,100,0.8\n")
    with pytest.raises(gj.ConfigError, match="kind = 'sheared'"):
        read_csv_tests(f, "sheared")
    with pytest.raises(gj.ConfigError, match="strain = 'true'"):
        read_csv_tests(f, "drained", strain="true")


def test_config_errors(tmp_path):
    base = {"law": {"name": "evesque"}, "data": [{"format": "csv", "path": "x.csv", "kind": "drained"}]}
    for doc, msg in [
        ({**base, "fit": {"free": ["E_typo"]}}, "fit.free: 'E_typo'"),
        ({**base, "fit": {"bounds": {"M": [3, 1]}}}, r"fit.bounds.M"),
        ({**base, "fit": {"method": "bfgs"}}, "fit.method"),
        ({**base, "fit": {"tol": 1}}, "unknown key"),
        ({"law": {"name": "evesque"}}, "no \\[\\[data\\]\\]"),
        ({**base, "data": [{"format": "xls", "path": "a"}]}, "format = 'xls'"),
        ({**base, "data": [{"format": "csv", "path": "a.csv", "kind": "sheared"}]}, "kind = 'sheared'"),
        ({**base, "extra": 1}, "unknown top-level"),
        ({**base, "weights": {"kind": {"triaxial": 1.0}}}, "weights.kind.triaxial: unknown key"),
        ({**base, "weights": {"kind": {"undrained": -1.0}}}, r"weights.kind.undrained = -1.0: expected a finite number >= 0"),
        ({**base, "weights": {"quantity": {"q": "x"}}}, "weights.quantity.q = 'x'"),
        ({**base, "weights": {"stage": {}}}, "weights.stage: unknown table"),
    ]:
        with pytest.raises(gj.ConfigError, match=msg):
            recipe.parse_recipe(doc, base=tmp_path)


# --- fitting -------------------------------------------------------------------------------

def _synthetic(P, cases, noise=0.0, seed=1):
    law = gj.EvesqueIsotropic()
    rng = np.random.default_rng(seed)
    tests = []
    runs = []
    for p0, e0 in cases:
        prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.2"))
        runs.append(gj.check(gj.simulate(law, P, prog, gj.initial_state(p=p0, e=e0), cal.FIT_OPTIONS)).columns())
    # noise of the size the residual weights assume (homoscedastic weighted residuals):
    # a fraction of each test's largest q, and of the largest epsv range of the group
    ev_range = max(np.ptp(c["epsv"]) for c in runs)
    for i, ((p0, e0), c) in enumerate(zip(cases, runs)):
        q = c["q"] + noise * np.max(c["q"]) * rng.standard_normal(len(c["q"]))
        ev = c["epsv"] + noise * ev_range * rng.standard_normal(len(c["q"]))
        tests.append(LabTest(id=f"S{i}", kind="drained", data={"eps1": c["eps1"], "q": q, "epsv": ev, "p": c["p"], "e": c["e"]},
                             p0=p0, e0=e0))
    return tests


TRUE = dict(gj.EvesqueIsotropic().default_params(), M=2.3, E_ref=25_000.0, n=0.8, Gamma=1.97, lam=0.032, k_p=3.3)
CASES = [(50.0, 0.95), (200.0, 0.93), (100.0, 0.76), (200.0, 0.74)]


@pytest.mark.slow
def test_joint_fit_of_drained_and_undrained_tests_with_kind_weights(monkeypatch):
    """Drained and undrained tests fitted together: a kind weight scales that kind's
    residual weights (and nothing else), and the joint fit recovers the parameters. Its
    evaluation simulates no fitted test again."""
    drained = _synthetic(TRUE, CASES[2:3])
    law = gj.EvesqueIsotropic()
    prog = gj.program(gj.undrained(1e-3, "eps1 >= 0.05"))
    c = gj.check(gj.simulate(law, TRUE, prog, gj.initial_state(p=100.0, e=0.76), cal.FIT_OPTIONS)).columns()
    und = LabTest(id="U", kind="undrained", data={"eps1": c["eps1"], "q": c["q"], "p": c["p"]}, p0=100.0, e0=0.76)
    tests = drained + [und]
    plain = {g.kind: g for g in cal.prepare_tests(tests, 20)}
    weighted = {g.kind: g for g in cal.prepare_tests(tests, 20, kind_weights={"undrained": 0.25})}
    for q in ("q", "p"):
        np.testing.assert_allclose(weighted["undrained"].weight[q], 0.25 * plain["undrained"].weight[q], rtol=1e-15)
    for q in ("q", "epsv"):
        np.testing.assert_array_equal(weighted["drained"].weight[q], plain["drained"].weight[q])
    simulated = []  # the groups the evaluation simulates apart from the fit
    run_groups = cal.simulate_groups_compiled

    def recording(law_, params_, groups_, options_, *args, **kwargs):
        simulated.extend(groups_)
        return run_groups(law_, params_, groups_, options_, *args, **kwargs)

    from granjax.calibration import _evaluate

    monkeypatch.setattr(cal, "simulate_groups_compiled", recording)
    monkeypatch.setattr(_evaluate, "simulate_groups_compiled", recording)
    res = cal.fit(law, tests, free=("M", "E_ref"), start=dict(TRUE, M=2.0, E_ref=20_000.0), n_points=20,
                  kind_weights={"undrained": 0.5}, log=None)
    assert {g.kind for g in res.groups} == {"drained", "undrained"}
    assert res.params["M"] == pytest.approx(TRUE["M"], rel=1e-4)
    assert res.params["E_ref"] == pytest.approx(TRUE["E_ref"], rel=1e-4)
    # every test is fitted, so the evaluation's trajectories are the ones the last
    # Jacobian rode on (at the optimum): nothing is simulated again, and the curves are
    # the single-path driver's at the fitted parameters
    assert simulated == []
    for t in tests:
        c = gj.check(gj.simulate(law, res.params, program_for(t)[0], gj.initial_state(p=t.p0, e=t.e0),
                                 cal.FIT_OPTIONS)).columns()
        # (atol: an undrained test's epsv is zero to round-off, 1e-16, in two programs
        # that XLA compiles apart)
        for q in ("eps1", "q", "p", "epsv"):
            np.testing.assert_allclose(res.evaluation.curves[t.id][q], c[q], rtol=1e-9,
                                       atol=1e-9 * np.abs(c[q]).max() + 1e-14)


def test_fit_argument_errors():
    tests = _synthetic(TRUE, CASES[:1])
    with pytest.raises(ValueError, match="free parameter"):
        cal.fit(gj.EvesqueIsotropic(), tests, free=("phi",), log=None)
    with pytest.raises(ValueError, match="outside its bounds"):
        cal.fit(gj.EvesqueIsotropic(), tests, start={"M": 10.0}, log=None)
    with pytest.raises(ValueError, match="method"):
        cal.fit(gj.EvesqueIsotropic(), tests, method="bfgs", max_iter=1, log=None)


def test_fit_settings_are_one_checked_object():
    """The fit's settings are one frozen object: a bad field raises an error naming it, a
    change is a new, checked object, and keyword fields beside it are the same object."""
    s = gj.FitSettings(free=["M"], bounds={"M": [1.0, 3]}, quantity_weights={"epsv": 1})
    assert s.free == ("M",) and s.bounds == {"M": (1.0, 3.0)} and s.quantity_weights == {"epsv": 1.0}
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.n_points = 10
    for bad, msg in (({"method": "bfgs"}, "method = 'bfgs'"), ({"starts": 0}, "starts = 0"),
                     ({"n_points": 2.5}, "n_points = 2.5"), ({"max_iter": True}, "max_iter = True"),
                     ({"bounds": {"M": [3, 1]}}, r"bounds.M = \[3, 1\]"),
                     ({"kind_weights": {"triaxial": 1}}, "kind_weights.triaxial: unknown key"),
                     ({"test_weights": {"T1": -1}}, "test_weights.T1 = -1")):
        with pytest.raises(ValueError, match=msg):
            gj.FitSettings(**bad)
        with pytest.raises(ValueError, match=msg):
            s.replace(**bad)
    with pytest.raises(TypeError, match="no field.*n_point"):
        s.replace(n_point=10)
    assert s.replace(n_points=12) == gj.FitSettings(free=("M",), bounds={"M": (1, 3)}, n_points=12,
                                                    quantity_weights={"epsv": 1.0})
    tests = _synthetic(TRUE, CASES[:1])
    law = gj.EvesqueIsotropic()
    a = cal.fit(law, tests, gj.FitSettings(free=("M",), n_points=10, max_iter=3), log=None, evaluate_tests=False)
    b = cal.fit(law, tests, free=("M",), n_points=10, max_iter=3, log=None, evaluate_tests=False)
    assert a.params == b.params and a.loss == b.loss and a.n_residuals == b.n_residuals == 10 * 2  # q and epsv


def test_a_recipe_is_read_once_into_frozen_objects(tmp_path):
    """A recipe is a frozen Recipe with its FitSettings; the recipe's own field names are
    in its errors; the command line's changes make a new one."""
    drained = {"format": "csv", "path": str(recipe.CALIBRATION_DIR / "demo" / "demo_drained.csv"), "kind": "drained",
               "test_id": "test_id", "tests": ["D1"]}
    doc = {"law": {"name": "evesque"}, "fit": {"free": ["M"], "n_points": 12, "start": "defaults"},
           "weights": {"quantity": {"epsv": 0.5}}, "data": [drained], "compare": {"law": "none"}}
    r = recipe.parse_recipe(doc, base=tmp_path)
    assert isinstance(r, gj.Recipe) and r.fit == gj.FitSettings(free=("M",), n_points=12,
                                                                 quantity_weights={"epsv": 0.5})
    assert r.free == ("M",) and [t.id for t in r.data] == ["D1"] and r.compare.laws == ()
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.cross_kind = True
    js = r.settings_json()
    assert js["n_points"] == 12 and js["quantity_weights"] == {"epsv": 0.5} and js["start"]["M"]["from"] == \
        "the law's default"
    for bad, msg in (({"fit": {"max_iter": 0}}, "fit.max_iter = 0"), ({"fit": {"free": "M"}}, "fit.free = 'M'"),
                     ({"weights": {"kind": {"undrained": "x"}}}, "weights.kind.undrained = 'x'"),
                     ({"fit": {"bounds": {"M": [2]}}}, r"fit.bounds.M = \[2\]")):
        with pytest.raises(gj.ConfigError, match=msg):
            recipe.parse_recipe(dict(doc, **bad), base=tmp_path)
    assert r.data_blocks == (recipe.DataBlock(path=Path(drained["path"]), format="csv", tests=("D1",),
                                              reading={"kind": "drained", "test_id": "test_id"}, where="data[0]"),)
    # every table is checked before any file is read: a bad [[validate]] stops a recipe whose
    # [[data]] file does not exist with the table's own error
    for bad, msg in (({"format": "xls"}, r"validate\[0\].format = 'xls'"),
                     ({"format": "csv", "tests": "U1"}, r"validate\[0\].tests = 'U1'"),
                     ({"path": "TMD", "kinds": ["triaxial"]}, r"validate\[0\].kinds = \['triaxial'\]"),
                     ({"path": "lab.dat", "kind": "drained"}, r"validate\[0\]: unknown key\(s\) kind for format 'kfs'"),
                     ({"path": "lab.xlsx"}, r"validate\[0\].path: 'lab.xlsx' is a spreadsheet workbook")):
        with pytest.raises(gj.ConfigError, match=msg):
            recipe.parse_recipe(dict(doc, data=[dict(drained, path="missing.csv")],
                                     validate=[dict({"path": "lab.csv"}, **bad)]), base=tmp_path)
    with pytest.raises(gj.ConfigError, match="--compare.law: law.name = 'nope'"):
        recipe.parse_comparison({"law": ["mcc", "nope"]}, "--compare")


def test_a_fit_runs_first_with_a_small_step_budget_and_falls_back_where_a_run_needs_more(monkeypatch):
    """Each evaluation of a fit runs first with FIRST_PASS_STEPS steps per phase; once a
    run ran out of them, the fit evaluates with the options' own max_steps (that
    evaluation and every later one). The result is a fit's without a first pass: the
    same to round-off (programs of two budgets, compiled apart), and bit for bit once it
    fell back."""
    from granjax.calibration import _fit

    budgets = []
    call = _fit.call_exported

    def recording(name, fn, args, *a, **k):
        if name == "residuals_and_jacobian":
            budgets.append(args[4].max_steps)
        return call(name, fn, args, *a, **k)

    monkeypatch.setattr(_fit, "call_exported", recording)
    tests = _synthetic(TRUE, CASES[:1])
    kw = dict(free=("M",), start=dict(TRUE, M=2.0), n_points=10, max_iter=4, log=None, evaluate_tests=False)
    full, first = cal.FIT_OPTIONS.max_steps, _fit.FIRST_PASS_STEPS
    assert first < full
    runs = {}
    for first_pass in (10**9, first, 8):  # none, the default, too small
        monkeypatch.setattr(_fit, "FIRST_PASS_STEPS", first_pass)
        budgets.clear()
        runs[first_pass] = (cal.fit(gj.EvesqueIsotropic(), tests, **kw), list(budgets))
    none, default, small = runs.values()
    assert set(none[1]) == {full}
    assert set(default[1]) == {first}  # a drained path to 20 %: a few dozen steps
    assert small[1][:2] == [8, full] and set(small[1][2:]) == {full}  # one fallback, then the full budget
    assert default[0].params["M"] == pytest.approx(none[0].params["M"], rel=1e-12)
    assert default[0].loss == pytest.approx(none[0].loss, rel=1e-10)
    assert small[0].params == none[0].params and small[0].loss == none[0].loss


def test_residuals_and_jacobian_match_finite_differences():
    """The LM Jacobian (jacfwd through the vmapped group) equals central differences."""
    import jax
    import jax.numpy as jnp

    tests = _synthetic(TRUE, CASES[:2])
    law = gj.EvesqueIsotropic()
    free = ("M", "E_ref", "k_p")
    groups = cal.prepare_tests(tests, 15)
    tight = gj.Options(rtol=1e-11, atol=1e-11, n_save=201, adjoint="forward")
    r = residual_fn(law, TRUE, free, groups, tight)
    th = jnp.array([2.2, 30_000.0, 3.0])
    J = np.asarray(jax.jacfwd(r)(th))
    for i in range(3):
        h = 1e-5 * float(th[i])
        F = (np.asarray(r(th.at[i].add(h))) - np.asarray(r(th.at[i].add(-h)))) / (2 * h)
        assert np.allclose(J[:, i], F, rtol=1e-5, atol=1e-7 * np.abs(F).max())


# --- the KFS run ---------------------------------------------------------------------------

@pytest.mark.slow
def test_kfs_drained_calibration(kfs, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataWarning)
        cfg = recipe.load_recipe(recipe.CALIBRATION_DIR / "kfs.toml")
    assert len(cfg.data) == 16 and all(t.kind == "drained" for t in cfg.data)
    cfg = dataclasses.replace(cfg, validate=tuple(t for t in cfg.validate if t.kind == "undrained")[:1],
                              compare=recipe.Comparison(laws=()))
    res, doc = job.run(cfg, tmp_path, log=None)
    assert res.starts[0]["history"][-1] < res.starts[0]["history"][0]  # converged from the default start
    M = res.params["M"]
    loose = [t for t in cfg.data if t.id in ("TMD1", "TMD2", "TMD3", "TMD5")]
    eta_end = np.mean([t.data["q"][-1] / t.data["p"][-1] for t in loose])
    assert abs(3 * M / (3 + M) / eta_end - 1) < 0.05
    fitdoc = json.loads((tmp_path / "fit.json").read_text())
    assert set(fitdoc["fit"]) == {t.id for t in cfg.data} and "validation" in fitdoc
    assert all(v["q"]["R2"] > 0.3 for v in fitdoc["fit"].values())
    for name in ("fit.png", "stress_dilatancy.png", "residuals.png", "tests_drained.png", "tests_undrained.png",
                 "summary.png"):
        assert_is_a_figure(tmp_path / name)
    assert "<img src='tests_undrained.png'" in (tmp_path / "report.html").read_text()
    summary = (tmp_path / "summary.csv").read_text()
    assert "TMU" in summary and ",predicted," in summary


@pytest.mark.slow
def test_kfs_hyperbolic_stiffness_fits_the_drained_tests(kfs):
    """The hyperbolic stiffness option on the real sand (calibration/kfs_hyperbolic.toml): the
    16 drained tests fitted from the recipe's start, converged and inside the bounds, to
    a median R^2(q) the density law does not reach (0.86 with kfs.toml: README there)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataWarning)
        cfg = recipe.load_recipe(recipe.CALIBRATION_DIR / "kfs_hyperbolic.toml")
    res = cal.fit(cfg.law, cfg.data, cfg.fit, start=cfg.params, log=None,
                  evaluate_tests=False)
    assert res.stop_reason in ("ftol", "xtol", "gtol") and not res.diagnostics["on_bound"]
    assert res.params["a_E"] > 1.1 and res.params["k_E"] > 1.0  # a curved approach, denser is stiffer
    sc = gj.scores(cfg.law, res.params, cfg.data, cfg.fit.n_points)
    assert np.median([d["q"]["R2"] for d in sc.values()]) > 0.93
    assert np.median([d["epsv"]["R2"] for d in sc.values()]) > 0.8
    assert min(d["q"]["R2"] for d in sc.values()) > 0.85
    assert all(np.isfinite(v) for v in res.se.values())


# --- the command line ----------------------------------------------------------------------

@pytest.mark.slow
def test_calibrate_files_on_the_command_line(tmp_path, monkeypatch):
    import threading

    from granjax._cli import main
    from granjax.calibration import _fit, _job

    # the side-by-side fit starts once the main fit's program is traced (its tracing would
    # otherwise take turns with the main fit's, under Python's lock)
    events, prepare, compare = [], _fit.prepare_exported, _job.compare_fits

    def traced(*args, **kwargs):
        out = prepare(*args, **kwargs)
        events.append(("traced", threading.current_thread() is threading.main_thread()))
        return out

    def comparisons(*args, **kwargs):
        events.append(("comparisons", threading.current_thread() is threading.main_thread()))
        return compare(*args, **kwargs)

    monkeypatch.setattr(_fit, "prepare_exported", traced)
    monkeypatch.setattr(_job, "compare_fits", comparisons)

    # only M and E_ref are fitted: the other parameters of the data are the law's defaults
    truth = dict(gj.EvesqueIsotropic().default_params(), M=2.3, E_ref=25_000.0)
    tests = _synthetic(truth, CASES[:2], noise=0.005)
    f = tmp_path / "lab.csv"
    with f.open("w") as fh:
        fh.write("test,eps1,q,p,epsv,e\n")
        for t in tests:
            for j in range(t.n):
                fh.write(f"{t.id},{t.data['eps1'][j]},{t.data['q'][j]},{t.data['p'][j]},{t.data['epsv'][j]},{t.data['e'][j]}\n")
    out = tmp_path / "report"
    assert main(["calibrate", str(f), "--kind", "drained", "--test-id", "test", "--free", "M,E_ref",
                 "--compare", "evesque", "-o", str(out)]) == 0
    assert events[:2] == [("traced", True), ("comparisons", False)], events
    doc = json.loads((out / "fit.json").read_text())
    # the side-by-side fit (here the law's full default parameter set; mcc in kfs.toml)
    assert set(doc["parameters"]) == {"M", "E_ref"} and doc["comparison"]["law"] == "evesque"
    assert set(doc["comparison"]["parameters"]) == {"M", "E_ref", "n", "Gamma", "lam", "k_p"}
    assert "error" not in doc["comparison"] and doc["comparison"]["loss"] > 0
    assert doc["parameters"]["M"]["value"] == pytest.approx(2.3, rel=0.02)
    # the report formats what fit.json stores: the summary table has every test with the
    # R² of both laws, the curves file both laws' curves, the page the table and figures
    rows = (out / "summary.csv").read_text().splitlines()
    assert rows[0] == ("test,kind,role,R2 q [evesque],R2 q [evesque (comparison)],R2 epsv [evesque],"
                       "R2 epsv [evesque (comparison)]")
    ids = [r.split(",")[0] for r in rows[1:]]
    assert ids == [t.id for t in tests] + ["median", "worst"]  # then the cross-kind rows
    median = rows[-2].split(",")
    assert median[:3] == ["median", "drained", "fitted"]
    assert float(median[3]) == pytest.approx(np.median([doc["fit"][t.id]["q"]["R2"] for t in tests]), rel=1e-5)
    for r in rows[1:-2]:
        tid, _, role, q, q_compare = r.split(",")[:5]
        assert role == "fitted" and float(q) == pytest.approx(doc["fit"][tid]["q"]["R2"], rel=1e-5)
        assert float(q_compare) == pytest.approx(doc["comparison"]["fit"][tid]["q"]["R2"], rel=1e-5)
    curves = (out / "model_curves.csv").read_text().splitlines()
    assert curves[0].startswith("law,test,eps1 [-],sig1 [kPa]") and {c.split(",")[1] for c in curves[1:]} == {t.id for t in tests}
    assert {c.split(",")[0] for c in curves[1:]} == {"evesque", "evesque (comparison)"}
    page = (out / "report.html").read_text()
    for name in ("summary.png", "fit.png", "tests_drained.png", "stress_dilatancy.png", "residuals.png"):
        assert f"src='{name}'" in page
        assert_is_a_figure(out / name)
    assert "stop reason" in page and "Comparison: evesque" in page and all(t.id in page for t in tests)
    assert "Across kinds" in page
    unknown = tmp_path / "which.csv"  # no volumetric strain, no pore pressure: drained or undrained?
    unknown.write_text("eps1,q,p,e\n0,0,100,0.7\n0.01,30,110,0.7\n0.02,50,117,0.7\n")
    assert main(["calibrate", str(unknown), "-o", str(tmp_path / "which")]) == 2
    assert not (tmp_path / "which").exists()


def test_two_step_config_params_from_and_predicted_comparison(tmp_path):
    """``[law] params_from`` takes the start values of an earlier report (explicit
    ``[law.params]`` win); ``[compare] free = []`` predicts with them instead of refitting."""
    from granjax.calibration._recipe import CALIBRATION_DIR, parse_recipe as parse_config
    from granjax.calibration._job import _compare_fit
    from granjax._status import ConfigError

    earlier = tmp_path / "step1" / "fit.json"
    earlier.parent.mkdir()
    earlier.write_text(json.dumps({"parameters": {"M": {"value": 2.3, "se": 0.01}, "E_ref": {"value": 25000.0, "se": 1}},
                                   "fixed": {"p_ref": 100.0, "delta_inf": 0.1, "n": 0.8}}))
    undrained = {"format": "csv", "path": str(CALIBRATION_DIR / "demo" / "demo_undrained.csv"), "kind": "undrained",
                 "test_id": "test_id", "tests": ["U1"]}
    doc = {"law": {"name": "evesque_induced", "params_from": "step1/fit.json", "params": {"delta_inf": 0.6}},
           "fit": {"free": ["delta_inf", "xi0"]}, "data": [undrained], "compare": {"law": "evesque", "free": []}}
    cfg = parse_config(doc, base=tmp_path)
    assert cfg.params["M"] == 2.3 and cfg.params["E_ref"] == 25000.0 and cfg.params["n"] == 0.8
    assert cfg.params["delta_inf"] == 0.6  # explicit beats the earlier report
    res = _compare_fit("evesque", cfg.data, cfg, log=None)
    assert res.free == () and res.params["M"] == 2.3 and "delta_inf" not in res.params
    # the prediction's loss is its residuals' sum of squares, rebuilt here from the model
    # values it stored (a second, jitted run) and the residual's definition: (model - data)
    # / (the test's largest |value| sqrt(n_points)) for the stresses q and p
    ssr, n = 0.0, 0
    for g, vals in res.evaluation.sampled:
        for q in ("q", "p"):
            data = np.asarray(g.data[q])
            scale = np.max(np.abs(data), axis=1, keepdims=True) * np.sqrt(data.shape[1])
            ssr += float(np.sum(((np.asarray(vals[q]) - data) / scale) ** 2))
            n += data.size
    assert res.loss == pytest.approx(ssr, rel=1e-9) and res.n_residuals == n and res.loss > 0
    # errors name the field
    for bad, match in (({"law": dict(doc["law"], params_from="nope/fit.json")}, "law.params_from = .*no such file"),
                       ({"compare": {"law": "evesque", "free": ["phi"]}}, "compare.free"),
                       ({"compare": {"law": "evesque", "refit": True}}, "compare: unknown key")):
        with pytest.raises(ConfigError, match=match):
            parse_config(dict(doc, **bad), base=tmp_path)
    (tmp_path / "step1" / "bad.json").write_text("{}")
    with pytest.raises(ConfigError, match="not a granjax fit.json"):
        parse_config(dict(doc, law=dict(doc["law"], params_from="step1/bad.json")), base=tmp_path)
