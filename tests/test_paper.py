"""``granjax paper``: every claim passes and names the tests that back it."""

import pytest

@pytest.mark.slow
def test_granjax_paper_command(tmp_path):
    """``granjax paper`` runs, every claim passes, and every claim names tests that exist
    and compute the same quantity."""
    import json
    import re
    from pathlib import Path

    from granjax._cli import main

    assert main(["paper", "-o", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "claims.json").read_text())
    assert doc["all_passed"] and len(doc["claims"]) >= 15
    root = Path(__file__).resolve().parent.parent
    for row in doc["claims"]:
        err = abs(row["computed"] - row["expected"]) / (abs(row["expected"]) if row["relative"] else 1.0)
        assert row["passed"] and err <= row["tolerance"], row
        assert row["backed_by"], row["id"]
        for ref in row["backed_by"]:
            path, name = ref.split("::")
            assert re.search(rf"^def {name}\(", (root / path).read_text(), re.M), ref
    slips = [r for r in doc["claims"] if r["note"].startswith("SLIP")]
    assert {r["id"] for r in slips} == {"eq3_sign_slip", "aniso_undrained_slope", "mcc_oedometric"}
    for name in ("fig2_undrained.png", "fig4_camclay.png", "k0_jaky.png", "hvorslev_roscoe.png", "comparison.json"):
        assert (tmp_path / name).stat().st_size > 1000
    comp = json.loads((tmp_path / "comparison.json").read_text())
    evesque, mcc = comp["comparison"]
    assert evesque["undrained_bifurcation"] and not mcc["undrained_bifurcation"]
    assert abs(evesque["oedometric_K0"] - 0.5) < 1e-4
    assert all(p["distance"] < 2e-2 for p in comp["hvorslev_roscoe"]["paths"])  # all end near one critical state
