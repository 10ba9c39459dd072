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
    assert doc["all_passed"] and len(doc["claims"]) >= 22
    ids = {r["id"] for r in doc["claims"]}
    assert {"remark1_K0_power", "remark2_hostun_K0", "remark3_anisotropic_K0", "remark4_dp0_means_nu_prime_is_nu",
            "remark5_alpha_one", "camclay_undrained_oc_turns", "camclay_elastic_oedometric_slope",
            "branch_dissipation"} <= ids
    energy = next(r for r in doc["claims"] if r["id"] == "branch_dissipation")
    assert energy["note"].startswith("NOT REPRODUCED") and energy["computed"] > 0  # characteristic takes more work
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
    not_reproduced = {r["id"] for r in doc["claims"] if r["note"].startswith("NOT REPRODUCED")}
    assert not_reproduced == {"branch_dissipation", "hvorslev_one_plane", "hvorslev_loose_side"}
    for name in ("fig2_undrained.png", "fig4_camclay.png", "k0_jaky.png", "hvorslev_roscoe.png", "comparison.json"):
        assert (tmp_path / name).stat().st_size > 1000
    comp = json.loads((tmp_path / "comparison.json").read_text())
    evesque, mcc, occ = comp["comparison"]
    assert "original" in occ["model"] and "modified" in mcc["model"]
    # the appendix's comparison, asserted: the incremental model bifurcates onto q = M'' p
    # (M'' = 1.2), keeps Jaky's K0 and contracts M/(1+M) at the origin; both Cam-clays
    # (normally consolidated) lose p undrained without a bifurcation and contract
    assert evesque["undrained_bifurcation"] and abs(evesque["undrained_eta_at_bifurcation"] - 1.2) < 1e-6
    assert abs(evesque["oedometric_K0"] - 0.5) < 1e-4
    assert abs(evesque["drained_initial_dilatancy"] - 2.0 / 3.0) < 1e-12
    for cc in (mcc, occ):
        assert not cc["undrained_bifurcation"] and cc["undrained_p_end_over_p0"] < 1.0
        assert cc["drained_initial_dilatancy"] > 0
    assert abs(mcc["oedometric_K0"] - 0.5) > 0.05  # MCC's K0 is not Jaky's (0.671 in the kappa -> 0 limit)
    hr = comp["hvorslev_roscoe"]  # the analysis itself is asserted in tests/test_hvorslev.py
    assert {(p["kind"], p["side"]) for p in hr["paths"]} >= {("drained", "dense"), ("drained", "loose"),
                                                              ("undrained", "dense"), ("undrained", "loose")}
    assert {"hvorslev_drained_arrival", "hvorslev_one_plane", "hvorslev_loose_side", "hvorslev_true_triaxial",
            "hvorslev_loose_state_rowe"} <= ids
