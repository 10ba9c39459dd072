"""The command line: every example program runs; the default job writes its files."""

import json
from pathlib import Path

import numpy as np
import pytest

import granjax as gj
from granjax._cli import main

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.toml"))


@pytest.mark.slow
@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_every_example_program_runs(path, tmp_path):
    out, png = tmp_path / "out.csv", tmp_path / "out.png"
    assert main(["simulate", str(path), "-o", str(out), "--plot", str(png)]) == 0
    data = gj.read_csv(out)
    assert set(gj.COLUMNS) <= set(data)
    assert len(data["t"]) >= 2 and all(np.all(np.isfinite(v)) for v in data.values())
    assert png.stat().st_size > 10_000
    cfg = gj.load_program(path)
    last = cfg.program.stages[-1].until
    assert data[last.quantity][-1] == pytest.approx(float(last.value), abs=1e-9 * max(1, abs(float(last.value))))


def test_example_undrained_shape(tmp_path):
    path = [p for p in EXAMPLES if p.stem == "undrained"][0]
    out = tmp_path / "u.csv"
    assert main(["simulate", str(path), "-o", str(out)]) == 0
    d = gj.read_csv(out)
    pre, post = d["branch"] == 0, d["branch"] == 1
    np.testing.assert_allclose(d["p"][pre], 100.0, atol=1e-9)
    np.testing.assert_allclose(d["eta"][post], 1.2, atol=1e-9)


@pytest.mark.slow
def test_default_job(tmp_path):
    assert main(["-o", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["oedometric"]["K0_computed"] == pytest.approx(0.5, abs=1e-4)
    assert summary["undrained_characteristic"]["eta_at_bifurcation"] == pytest.approx(1.2, abs=1e-9)
    M = summary["params"]["M"]
    for key in summary:
        if key.startswith("drained_e"):
            assert summary[key]["depsv_deps1_origin"] == pytest.approx(M / (1 + M), abs=1e-12)
    for name in ("drained.png", "undrained.png", "oedometric.png"):
        assert (tmp_path / name).stat().st_size > 10_000
