"""Prediction across kinds: the oedometer seating rule, the cross-kind table of every
report (fit.json, summary.csv, report.html), several comparison laws side by side, and
the cross-kind protocol of ``granjax calibrate --cross-kind``."""

import json

import numpy as np
import pytest

import granjax as gj
from granjax._status import ConfigError
from granjax.calibration._fit import prediction
from granjax.calibration._kinds import OEDOMETER_SEATING_STRESS
from granjax.calibration._labdata import read_csv_tests
from granjax.calibration._programs import initial_sigma, prepare_tests
from granjax.calibration._recipe import CALIBRATION_DIR, parse_recipe as parse_config
from granjax.calibration._report import cross_kind_rows, kind_table, write_report
from granjax.laws._registry import make_law
from _images import assert_is_a_figure

DEMO = CALIBRATION_DIR / "demo"


def _oedometer_csv(tmp_path):
    """A record from sigma1 = 0 with a bedding phase, loading to 400, unloading to 0."""
    sig = np.concatenate([[0.0, 2.0, 5.0, 8.0, 12.0, 20.0, 50.0, 100.0, 200.0, 400.0],
                          [200.0, 50.0, 12.0, 5.0, 0.0]])
    e = np.concatenate([[1.00, 0.99, 0.98, 0.975, 0.970, 0.965, 0.958, 0.952, 0.946, 0.940],
                        [0.941, 0.943, 0.945, 0.946, 0.947]])
    f = tmp_path / "oed.csv"
    f.write_text("test,sig1,eps1,e\n" + "".join(
        f"OE,{s},{(1.0 - x) / 2.0},{x}\n" for s, x in zip(sig, e)))
    return f, sig, e


def test_the_oedometer_seating_rule(tmp_path):
    """Modelled and scored from where the first loading reaches the seating stress, from
    the void ratio measured there; the points below it (bedding, the unloading's tail)
    are not scored; the same rows for fitting and scoring."""
    f, sig, e = _oedometer_csv(tmp_path)
    (t,) = read_csv_tests(f, "oedometric", test_id="test", units={"eps1": "-"}, strain="logarithmic")
    assert OEDOMETER_SEATING_STRESS == 10.0
    assert t.p0 == 10.0 and t.first == 4
    assert t.e0 == pytest.approx(0.975 + (10.0 - 8.0) / 4.0 * (0.970 - 0.975))
    np.testing.assert_allclose(initial_sigma(t), [10.0, 5.0, 5.0])
    (g,) = prepare_tests([t], n_points=8)
    picked = np.asarray(g.x[0])
    assert picked.min() >= OEDOMETER_SEATING_STRESS and 400.0 in picked and 12.0 in picked
    assert np.asarray(g.state0.v)[0] == pytest.approx(1.0 + t.e0)
    # a record that never reaches the seating stress: one line naming the test
    bad = tmp_path / "low.csv"
    bad.write_text("test,sig1,eps1,e\nX,0,0,1.0\nX,3,0.001,0.99\nX,6,0.002,0.98\nX,9,0.003,0.97\n")
    with pytest.raises(ConfigError, match="never reaches the seating stress 10 kPa"):
        read_csv_tests(bad, "oedometric", test_id="test", units={"eps1": "-"}, strain="logarithmic")


def test_an_oedometer_point_at_a_reversal_takes_its_own_segments_end():
    """A measured point at the reversal stress (the stop of its segment) takes the model's
    value at the end of its own segment, wherever the event located that end within its
    tolerance: a model segment ending 1e-9 kPa short of the point once took the value at
    the end of the whole trajectory (the last reloading's void ratio), which made the
    oedometers' scores depend on round-off."""
    from types import SimpleNamespace

    from granjax.calibration._residuals import _interp_column

    s1 = np.concatenate([np.linspace(10.0, 400.0 - 1e-9, 20), np.linspace(400.0 - 1e-9, 50.0, 10),
                         np.linspace(50.0, 800.0, 15), np.full(5, 800.0)])
    e = np.concatenate([np.linspace(0.80, 0.75, 20), np.linspace(0.75, 0.76, 10), np.linspace(0.76, 0.70, 15),
                        np.full(5, 0.70)])
    stage = np.concatenate([np.zeros(20), np.ones(10), np.full(15, 2), np.full(5, 2)]).astype(int)
    tr = SimpleNamespace(valid=np.arange(50) < 45, e=e, stage=stage,
                         sigma=np.stack([s1, s1 / 2, s1 / 2], axis=1))
    x = np.array([10.0, 200.0, 400.0, 400.0, 50.0, 50.0, 800.0])
    seg = np.array([0, 0, 0, 1, 1, 2, 2])
    got = np.asarray(_interp_column(tr, x, seg, "oedometric", "e", 3))
    # linear in s1 along each segment
    expect = [0.80, 0.80 - 0.05 * 190.0 / (390.0 - 1e-9), 0.75, 0.75, 0.76, 0.76, 0.70]
    np.testing.assert_allclose(got, expect, atol=1e-9)


def test_kind_table_medians_worsts_and_rows():
    class T:
        def __init__(self, i, kind):
            self.id, self.kind = i, kind

    tests = [T("a", "drained"), T("b", "drained"), T("c", "drained"), T("u", "undrained"), T("o", "oedometric")]
    scores = {"a": {"q": {"R2": 0.9}, "epsv": {"R2": 0.5}}, "b": {"q": {"R2": 0.7}, "epsv": {"R2": 0.8}},
              "c": {"q": {"R2": 0.8}, "epsv": {"R2": float("nan")}}, "u": {"q": {"R2": -0.2}, "p": {"R2": 0.1}},
              "o": {"e": {"R2": 0.95}}}
    roles = {"a": "fitted", "b": "fitted", "c": "fitted", "u": "predicted", "o": "predicted"}
    table = kind_table(scores, tests, roles)
    assert table["fitted"]["drained"]["q"] == {"median": 0.8, "worst": 0.7, "n": 3, "tests": ["a", "b", "c"]}
    assert table["fitted"]["drained"]["epsv"]["worst"] == -np.inf  # a failed score is the worst
    assert table["predicted"]["undrained"]["p"]["median"] == 0.1 and "oedometric" in table["predicted"]
    assert "undrained" not in table["fitted"]
    rows = cross_kind_rows({"law": table})
    assert [(r["test"], r["kind"], r["role"]) for r in rows][:2] == [("median", "drained", "fitted"),
                                                                     ("worst", "drained", "fitted")]
    assert rows[0]["R2 q [law]"] == 0.8 and rows[1]["R2 q [law]"] == 0.7


def _demo_tests():
    drained = read_csv_tests(DEMO / "demo_drained.csv", "drained", test_id="test_id")
    undrained = read_csv_tests(DEMO / "demo_undrained.csv", "undrained", test_id="test_id")
    return drained, undrained


def test_a_report_with_two_comparison_laws_and_its_cross_kind_table(tmp_path):
    """Each comparison law is scored on the same fitted and predicted tests; the table has
    a block per law in fit.json, summary.csv and report.html."""
    drained, undrained = _demo_tests()
    main = prediction(gj.EvesqueIsotropic(), dict(M=2.3), drained, predict=undrained)
    others = [prediction(make_law("mcc"), {}, drained, predict=undrained),
              prediction(make_law("evesque_compression"), dict(M=2.3), drained, predict=undrained)]
    doc = write_report(tmp_path, main, drained, undrained, compare=others, log=None)
    assert [c["law"] for c in doc["comparisons"]] == ["camclay", "evesque_compression"]
    assert doc["comparison"]["law"] == "camclay"
    table = doc["cross_kind"]["table"]
    assert set(table) == {"evesque", "camclay", "evesque_compression"}
    for law, by_role in table.items():
        assert set(by_role) == {"fitted", "predicted"}
        assert by_role["fitted"]["drained"]["q"]["n"] == len(drained)
        assert by_role["predicted"]["undrained"]["p"]["n"] == len(undrained)
    # the table is the stored scores, aggregated
    mcc_q = [doc["comparisons"][0]["validation"][t.id]["q"]["R2"] for t in undrained]
    assert table["camclay"]["predicted"]["undrained"]["q"]["median"] == pytest.approx(np.median(mcc_q))
    assert "seating stress" in doc["oedometer_rule"]
    stored = json.loads((tmp_path / "fit.json").read_text())
    assert stored["cross_kind"]["table"]["camclay"]["predicted"]["undrained"]["q"]["worst"] == pytest.approx(min(mcc_q))
    header = (tmp_path / "summary.csv").read_text().splitlines()[0].split(",")
    assert {"R2 q [evesque]", "R2 q [camclay]", "R2 q [evesque_compression]", "R2 p [camclay]"} <= set(header)
    page = (tmp_path / "report.html").read_text()
    assert "Across kinds" in page and "Comparison: camclay" in page and "Comparison: evesque_compression" in page
    for name in ("tests_drained.png", "tests_undrained.png", "summary.png"):
        assert_is_a_figure(tmp_path / name)


def test_recipe_compare_lists_and_cross_kind_key(tmp_path):
    base = {"law": {"name": "evesque"}, "data": [{"format": "csv", "path": str(DEMO / "demo_drained.csv"),
                                                  "kind": "drained", "test_id": "test_id"}]}
    cfg = parse_config(dict(base, compare={"law": ["mcc", "hypoplastic"]}), base=tmp_path)
    assert cfg.compare.laws == ("mcc", "hypoplastic") and cfg.cross_kind is False
    assert parse_config(dict(base, compare={"law": "none"}), base=tmp_path).compare.laws == ()
    assert parse_config(dict(base, compare={"law": "mcc"}, cross_kind=True), base=tmp_path).cross_kind is True
    for doc, msg in ((dict(base, compare={"law": ["mcc", "hypoplastic"], "free": ["M"]}), "applies to one"),
                     (dict(base, compare={"law": ["mcc", "nope"]}), "compare.law: law.name = 'nope'"),
                     (dict(base, compare={"law": 3}), "compare.law = 3"),
                     (dict(base, cross_kind="yes"), "cross_kind = 'yes': expected true or false")):
        with pytest.raises(ConfigError, match=msg):
            parse_config(doc, base=tmp_path)


@pytest.mark.slow
def test_cross_kind_protocol_on_the_demo(tmp_path):
    """``granjax calibrate --cross-kind`` on the demo: the recipe's fit (drained, the
    undrained predicted) is the protocol's first row, the fit on all tests its second
    (without oedometers, the drained + oedometric row is the first's and is not rerun)."""
    from granjax._cli import main

    out = tmp_path / "report"
    assert main(["calibrate", "--cross-kind", "-o", str(out)]) == 0
    doc = json.loads((out / "fit.json").read_text())
    rows = doc["cross_kind"]["protocol"]
    assert {r["protocol"] for r in rows} == {"drained", "all"}
    first = [r for r in rows if r["protocol"] == "drained"]
    assert {(r["role"], r["kind"]) for r in first} == {("fitted", "drained"), ("predicted", "undrained")}
    # the first row is the report's own fit, reused
    q = next(r for r in first if r["role"] == "predicted" and r["quantity"] == "q")
    assert q["median"] == pytest.approx(doc["cross_kind"]["table"]["evesque"]["predicted"]["undrained"]["q"]["median"])
    every = [r for r in rows if r["protocol"] == "all"]
    assert {r["role"] for r in every} == {"fitted"} and all(r["converged"] for r in rows)
    assert "The cross-kind protocol" in (out / "report.html").read_text()


def test_the_cross_kind_parameters_predict_the_kfs_undrained_tests(kfs):
    """The parameters kfs_cross_kind.toml fits on the drained tests and the oedometers
    (examples/compression_undrained.toml, rounded; inputs, not expected values) predict
    both KFS undrained compression tests, which no drained-only Evesque law did
    (R²(q) <= -0.24); the isotropic law with the same parameters keeps p constant."""
    import tomllib

    from granjax.calibration._evaluate import scores
    from granjax.calibration._labdata import read_kfs_dir

    root = CALIBRATION_DIR.parent
    spec = tomllib.loads((root / "examples" / "compression_undrained.toml").read_text())["law"]
    law = make_law("evesque_compression", nu=spec["nu"], stiffness=spec["stiffness"])
    params = dict(law.default_params(), **spec["params"])
    tmu = read_kfs_dir(kfs / "TMU")
    got = scores(law, params, tmu)
    for tid in ("TMU1", "TMU5"):
        assert got[tid]["q"]["R2"] >= 0.7 and got[tid]["p"]["R2"] >= 0.6, (tid, got[tid])
    # the undrained extension test, read as one (eps1 falls) and predicted along its path:
    # its q better than the test's mean; its p stays near p0 (the extension zone is the
    # isotropic law's), where the sample contracts then dilates
    (tmu7,) = [t for t in tmu if t.id == "TMU7"]
    assert tmu7.direction == -1 and got["TMU7"]["status"] == ["OK"]
    assert got["TMU7"]["q"]["R2"] > 0.1, got["TMU7"]
    one_zone = make_law("evesque", nu=spec["nu"], stiffness=spec["stiffness"])
    iso = scores(one_zone, {k: v for k, v in params.items() if k in one_zone.parameter_names()}, tmu)
    assert all(iso[t]["p"]["R2"] < 0.3 for t in ("TMU1", "TMU5"))


def test_every_shipped_recipe_reads(kfs, tmp_path, monkeypatch):
    """The recipes of calibration/ parse against the KFS data (kfs_induced.toml takes its
    start from kfs.toml's report, ../kfs-report/fit.json: given here as a minimal one)."""
    import shutil

    from granjax.calibration._recipe import load_recipe as load_config

    monkeypatch.setenv("GRANJAX_KFS_DIR", str(kfs))
    for recipe in sorted(CALIBRATION_DIR.glob("*.toml")):
        if recipe.name == "kfs_induced.toml":
            (tmp_path / "calibration").mkdir()
            shutil.copy(recipe, tmp_path / "calibration" / recipe.name)
            (tmp_path / "kfs-report").mkdir()
            (tmp_path / "kfs-report" / "fit.json").write_text(
                json.dumps({"parameters": {"M": {"value": 2.3, "se": 0.01}}, "fixed": {}}))
            recipe = tmp_path / "calibration" / recipe.name
        cfg = load_config(recipe)
        assert cfg.data, recipe.name
    cfg = load_config(CALIBRATION_DIR / "kfs_cross_kind.toml")
    assert cfg.law.name == "evesque_compression" and cfg.compare.laws == ("mcc", "hypoplastic")
    assert {t.kind for t in cfg.data} == {"drained", "oedometric"} and {t.kind for t in cfg.validate} == {
        "undrained"}
