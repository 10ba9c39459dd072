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
    # the numbers of the claims, against closed forms written here (not granjax's own
    # pass/fail formula): M = 2 (phi = 30 degrees) for the Evesque law
    by_id = {r["id"]: r for r in doc["claims"]}
    assert abs(by_id["origin_contraction"]["computed"] - 2.0 / 3.0) < 1e-10  # M/(1+M)
    assert abs(by_id["eq3_sign_slip"]["computed"] + 2.0 / 3.0) < 1e-10  # the printed sign: -M/(1+M)
    assert abs(by_id["K0_phi30"]["computed"] - 0.5) < 1e-4  # Jaky: 1 - sin 30
    assert abs(by_id["K0_paper_35"]["computed"] - (1 - 0.573576)) < 0.02  # 1 - sin 35, to the paper's 2 %
    assert by_id["camclay_critical_state"]["computed"] < 1e-4  # |q/p / M - 1| and |v - CSL| at the end
    for row in doc["claims"]:
        assert row["passed"], row
        assert row["backed_by"], row["id"]
        for ref in row["backed_by"]:
            path, name = ref.split("::")
            assert re.search(rf"^def {name}\(", (root / path).read_text(), re.M), ref
    # what each row says of the paper's claim, apart from whether the check passed
    verdicts = {v: {r["id"] for r in doc["claims"] if r["verdict"] == v} for v in doc["verdicts"]}
    assert verdicts["corrected"] == {"eq3_sign_slip", "aniso_undrained_slope", "mcc_oedometric", "K0_paper_35",
                                     "K0_paper_40"}  # the paper states only K0 ~ 1 - sin phi
    assert verdicts["not_reproduced"] == {"branch_dissipation", "hvorslev_one_plane", "hvorslev_loose_side"}
    assert verdicts["extension"] == {"hvorslev_loose_state_rowe"}
    assert all(by_id[i]["note"].startswith("SLIP") for i in verdicts["corrected"])
    assert all(by_id[i]["note"].startswith("NOT REPRODUCED") for i in verdicts["not_reproduced"])
    counts = doc["counts"]
    assert counts["reproduced"] == len(doc["claims"]) - 9 and counts["checks_passed"] == counts["checks"]
    from _images import assert_is_a_figure

    for name in ("fig2_undrained.png", "fig4_camclay.png", "k0_jaky.png", "hvorslev_roscoe.png"):
        assert_is_a_figure(tmp_path / name)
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
