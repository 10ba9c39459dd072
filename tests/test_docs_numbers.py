"""The results the documents quote are today's: each number marked
``<!-- q: RECIPE PATH -->`` in README.md, docs/ and calibration/README.md is the recipe's
own (calibration/quoted.json, written by ``python calibration/quoted.py``) at the
precision printed, and quoted.json is what the code gives now for the cross-kind recipe
(its fit runs here; the demo's: tests/test_calibration_fits.py)."""

import dataclasses
import json
import re
import warnings
from pathlib import Path

import pytest

from granjax.calibration import _job as job
from granjax.calibration._labdata import DataWarning

ROOT = Path(__file__).resolve().parents[1]

QUOTED = json.loads((ROOT / "calibration" / "quoted.json").read_text())
DOCUMENTS = [ROOT / "README.md", ROOT / "calibration" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
MARK = re.compile(r"(?P<num>[-−]?\d+(?:\.\d+)?)<!-- q: (?P<name>\w+) (?P<path>\S+) -->")


def value(name, path):
    """The number at ``path`` (dot-separated keys) of entry ``name`` of quoted.json."""
    node = QUOTED[name]
    for key in path.split("."):
        node = node[key]
    return float(node)


def quotes():
    for doc in DOCUMENTS:
        text = doc.read_text()
        for m in MARK.finditer(text):
            yield doc.relative_to(ROOT), text[:m.start()].count("\n") + 1, m


def test_every_quoted_number_is_its_recipes_at_the_precision_printed():
    found = list(quotes())
    assert len(found) >= 20  # the README's, docs/index.md's and calibration/README.md's
    wrong = []
    for doc, line, m in found:
        printed = float(m["num"].replace("−", "-"))
        decimals = len(m["num"].split(".")[1]) if "." in m["num"] else 0
        try:
            got = value(m["name"], m["path"])
        except (KeyError, TypeError):
            wrong.append(f"{doc}:{line}: {m['name']} {m['path']} is not in calibration/quoted.json")
            continue
        if abs(got - printed) > 0.5 * 10 ** -decimals + 1e-12:
            wrong.append(f"{doc}:{line}: quotes {m['num']} for {m['name']} {m['path']}, which is {got:.{decimals}f}")
    assert not wrong, "\n".join(wrong)


def agrees(entry, doc, fitted_keys=("fit", "validation")):
    """The main law's loss and scores of a run agree with a quoted.json entry."""
    assert doc["loss"] == pytest.approx(entry["loss"], rel=1e-4)
    for part in fitted_keys:
        for tid, scores in entry[part].items():
            for q, d in scores.items():
                if q != "status":
                    assert doc[part][tid][q]["R2"] == pytest.approx(d["R2"], abs=2e-4), (part, tid, q)


@pytest.mark.slow
def test_the_cross_kind_recipes_numbers_are_todays(kfs, tmp_path, monkeypatch):
    """The recipe's own fit (its comparisons and protocol come from the same run of
    calibration/quoted.py and are not repeated here)."""
    from granjax.calibration._recipe import CALIBRATION_DIR, Comparison, load_recipe

    monkeypatch.setenv("GRANJAX_KFS_DIR", str(kfs))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataWarning)
        cfg = load_recipe(CALIBRATION_DIR / "kfs_cross_kind.toml")
    cfg = dataclasses.replace(cfg, compare=Comparison(laws=()), fit=cfg.fit.replace(uncertainty="laplace"))
    _, doc = job.run(cfg, tmp_path, log=None)
    agrees(QUOTED["kfs_cross_kind"], doc)
    agrees(QUOTED["kfs_cross_kind_laplace"], doc)  # the uncertainty changes no fit
    uncertainty_agrees(QUOTED["kfs_cross_kind_laplace"]["uncertainty"], doc["uncertainty"])


def uncertainty_agrees(entry, u):
    """An uncertainty's coverage, noise levels and intervals agree with a quoted.json entry
    (its samples are drawn from the fit's seed: the same numbers to round-off, which may
    move a point across a band's edge)."""
    assert u["coverage"] == pytest.approx(entry["coverage"], abs=0.02)
    assert u["coverage_predicted"] == pytest.approx(entry["coverage_predicted"], abs=0.02)
    for kind, qs in entry["noise"].items():
        for q, sigma in qs.items():
            assert u["noise"][kind][q]["sigma"] == pytest.approx(sigma, rel=1e-4), (kind, q)
    for k, v in entry["parameters"].items():
        for stat in ("mean", "q05", "q95"):
            assert u["parameters"][k][stat] == pytest.approx(v[stat], rel=1e-4, abs=1e-12), (k, stat)


@pytest.mark.slow
def test_the_demo_uncertainty_numbers_are_todays(tmp_path):
    from granjax.calibration._demo import demo_recipe

    cfg = demo_recipe(out=tmp_path)
    _, doc = job.run(dataclasses.replace(cfg, fit=cfg.fit.replace(uncertainty="laplace")), tmp_path, log=None)
    agrees(QUOTED["demo_laplace"], doc)
    uncertainty_agrees(QUOTED["demo_laplace"]["uncertainty"], doc["uncertainty"])
