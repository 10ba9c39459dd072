"""``granjax paper``: the paper's checkable content regenerated from the code.

Writes ``claims.json`` (claim, what the paper states, what granjax computes, the
expected value, tolerance, pass/fail, the tests that compute the same thing, and a note
for the three places where the printed paper slips), ``comparison.json`` (the appendix's
incremental model vs Cam-clay, path by path, as numbers) and the figures:
``fig2_undrained.png``, ``fig4_camclay.png``, ``k0_jaky.png``, ``hvorslev_roscoe.png``.

The Evesque law uses Rowe's ``M = 2`` (phi = 30°), whose triaxial critical ratio is
``M'' = 3M/(3+M) = 1.2``: the Cam-clay models use ``M = 1.2``, so both describe the same
critical state.
"""

from __future__ import annotations

from pathlib import Path

import jax.numpy as jnp
import numpy as np

from ..driver import _stage as st
from .._runtime import release_if_near_map_limit
from ..laws import CamClay, camclay_oedometric_eta_limit
from .._conventions import M_triaxial, rowe_M_from_phi
from ..driver import Options, check, initial_state, response, simulate
from ..laws import EvesqueAnisotropic, EvesqueIsotropic, oedometric_K0_rowe, undrained_slope_anisotropic
from ._hvorslev import drained_end, hvorslev_roscoe
from ..laws import StateRowe
from .._io import write_json
from ..laws import PowerStiffness


#: What a row says of the paper's claim, apart from whether granjax's own check passed
#: (``passed``): the check of a claim that is not reproduced passes when granjax computes
#: what the note says instead.
VERDICTS = {
    "reproduced": "the paper's claim holds as printed",
    "corrected": "the claim holds once a slip of the printed paper is corrected (the note says which)",
    "not_reproduced": "the claim does not hold for the paper's law; the check asserts what holds instead",
    "extension": "not a claim of the paper: what granjax's extension of the law does on the same question",
}
#: The rows whose verdict is not "reproduced".
_VERDICT_OF = {
    "eq3_sign_slip": "corrected", "aniso_undrained_slope": "corrected", "mcc_oedometric": "corrected",
    "branch_dissipation": "not_reproduced", "hvorslev_one_plane": "not_reproduced",
    "hvorslev_loose_side": "not_reproduced", "hvorslev_loose_state_rowe": "extension",
    # the paper states only K0 ~ 1 - sin phi; these values are the corrected derivation's
    "K0_paper_35": "corrected", "K0_paper_40": "corrected",
}


def _row(rows, id, claim, paper, expected, computed, tol, backed_by, note="", relative=False):
    err = abs(computed - expected) / (abs(expected) if relative else 1.0)
    verdict = _VERDICT_OF.get(id, "reproduced")
    rows.append(dict(
        id=id, claim=claim, paper=paper, expected=float(expected), computed=float(computed),
        tolerance=float(tol), relative=relative, error=float(err), passed=bool(err <= tol),
        verdict=verdict, verdict_meaning=VERDICTS[verdict], backed_by=list(backed_by), note=note,
    ))


def verdict_counts(rows) -> dict:
    """How many rows of each verdict, and how many of granjax's checks passed."""
    out = {v: sum(r["verdict"] == v for r in rows) for v in VERDICTS}
    out["checks_passed"] = sum(r["passed"] for r in rows)
    out["checks"] = len(rows)
    return out


def _dilatancy(law, params, stage, sigma, v):
    _, deps, _, _ = response(law, params, stage, jnp.asarray(sigma, dtype=float), v)
    return float(deps.sum() / deps[0])


def branch_dissipation(char, through, d_eps1=0.002):
    """Work on the two branches past the undrained singular point (``char``, ``through``:
    trajectory columns of the same sample), over ``d_eps1``: ``integral sigma . deps``, and
    ``integral q deps1``, which it equals when both branches strain alike,
    ``deps = (1, -1/2, -1/2) deps1`` (eps_v = 0, axisymmetric)."""
    k = int(np.argmax(char["branch"] == 1))
    e_b = float(char["eps1"][k])

    def works(c):
        m = (c["eps1"] >= e_b) & (c["eps1"] <= e_b + d_eps1)
        full = sum(float(np.trapezoid(c[f"sig{i}"][m], c[f"eps{i}"][m])) for i in (1, 2, 3))
        return full, float(np.trapezoid(c["q"][m], c["eps1"][m]))

    (w_c, q_c), (w_t, q_t) = works(char), works(through)
    return dict(work_characteristic=w_c, work_through=w_t, q_work_characteristic=q_c, q_work_through=q_t,
                difference=w_c - w_t, q_difference=q_c - q_t)


def oedometric_K0_fixed_point(nu_of_x, lo=0.05, hi=0.999):
    """The asymptote of Eq. (9) for any ``nu = g(s3/s1)``: the root of ``K (1 - g(K)) = g(K)``
    (where ``ds3/ds1 = nu/(1 - nu)`` equals ``s3/s1``), by bisection."""
    f = lambda K: K * (1.0 - nu_of_x(K)) - nu_of_x(K)  # noqa: E731
    a, b = lo, hi
    if f(a) * f(b) > 0:
        raise ValueError("no oedometric fixed point in the bracket")
    for _ in range(200):
        m = 0.5 * (a + b)
        if f(a) * f(m) <= 0:
            b = m
        else:
            a = m
    return 0.5 * (a + b)


def oedometric_K0(law, params, ratio=100.0):
    """``s3/s1`` of an oedometric compression from ``p = 100`` to ``s1 = ratio * 100``."""
    prog = st.program(st.oedometric(1.0, f"sig1 >= {100.0 * ratio}"))
    tr = check(simulate(law, params, prog, initial_state(p=100.0, e=0.8)), prog)
    return float(tr.final("sig3") / tr.final("sig1"))


def remarks(rows, P):
    """The paper's remarks 1-5 on the oedometric K0 and the anisotropic response."""
    from ..laws import EvesqueInducedAnisotropy
    from ..laws import BrokenRowe, PowerNu

    law = EvesqueIsotropic()

    def g(law, params):
        return lambda K: float(law.nu_law.nu(params, jnp.array([1.0, K, K])))

    # 1. any nu = g(s3/s1) has an asymptotic K0: the fixed point of Eq. (9)
    for name, nu_law, extra in (("power", PowerNu(), dict(beta_lo=1.6, beta_hi=1.6)),):
        law_r = EvesqueIsotropic(nu_law=nu_law)
        Pr = dict(law_r.default_params(), **{k: v for k, v in P.items() if k in law_r.parameter_names()}, **extra)
        fixed = oedometric_K0_fixed_point(g(law_r, Pr))
        _row(rows, f"remark1_K0_{name}", f"a non-Rowe nu-law ({name}) has its own asymptotic oedometric K0",
             "remark 1: K0 exists for any nu = g(s3/s1), the fixed point of Eq. 9", fixed,
             oedometric_K0(law_r, Pr), 1e-3, ["tests/test_claims.py::test_remark1_any_nu_law_has_an_oedometric_asymptote"],
             note=f"Rowe's K0 is {float(oedometric_K0_rowe(P['M'])):.4f}")
    # 2. a Hostun-like deviation from Rowe above s3/s1 = 0.6 leaves K0 unchanged
    law_h = EvesqueIsotropic(nu_law=BrokenRowe())
    worst = 0.0
    for beta in (0.4, 2.5):
        Ph = dict(law_h.default_params(), **{k: P[k] for k in ("M", "E_ref", "n", "p_ref")}, beta_hi=beta, x_break=0.6)
        K0h = oedometric_K0(law_h, Ph)
        worst = max(worst, abs(K0h - float(oedometric_K0_rowe(P["M"]))))
    _row(rows, "remark2_hostun_K0", "Rowe broken above s3/s1 = 0.6 (beta_hi 0.4 and 2.5): K0 unchanged (worst deviation)",
         "remark 2: K0 stays Rowe's when Rowe holds below s3/s1 = 0.6", 0.0, worst, 1e-3,
         ["tests/test_claims.py::test_remark2_hostun_deviation_keeps_K0"])
    # 3. alpha - nu'' = 1 - nu keeps K0 (the strain-induced anisotropy, nu'' = nu)
    ind = EvesqueInducedAnisotropy()
    Pi = dict(ind.default_params(), delta_inf=0.7, xi0=0.001)
    _row(rows, "remark3_anisotropic_K0", "an anisotropic response with alpha - nu'' = 1 - nu (induced, delta = 0.7)",
         "remark 3: the same K0 if alpha - nu'' = 1 - nu", oedometric_K0(law, P), oedometric_K0(ind, Pi), 1e-6,
         ["tests/test_responses.py::test_induced_anisotropy_keeps_jaky_K0"], relative=True)
    # 4. with alpha - nu'' = 1 - nu, dp = 0 on the undrained path iff nu' = nu
    sig = jnp.array([180.0, 100.0, 100.0])
    nu = float(law.nu(P, sig))
    slopes = [undrained_slope_anisotropic(nu, nu + d, nu, 1.0) for d in (0.0, 0.05)]
    _row(rows, "remark4_dp0_means_nu_prime_is_nu", "undrained dp/dq with nu'' = nu, alpha = 1: zero iff nu' = nu",
         "remark 4: dp = 0 in the first undrained stage implies nu = nu'", 0.0, 1.0 / float(slopes[0]), 1e-12,
         ["tests/test_claims.py::test_remark4_and_5_axisymmetric_tests_see_alpha_minus_nu_dprime"],
         note=f"nu' = nu + 0.05 gives dq/dp = {float(slopes[1]):.3g}")
    # 5. axisymmetric tests see alpha - nu'' only: alpha = 1 loses nothing
    _row(rows, "remark5_alpha_one", "(alpha, nu'') = (1, 0.25) and (1.3, 0.55): the same drained, undrained and "
         "oedometric increments at sheared states (largest relative difference)",
         "remark 5: alpha = 1 without loss of generality", 0.0, alpha_one_difference(P), 1e-12,
         ["tests/test_claims.py::test_remark4_and_5_axisymmetric_tests_see_alpha_minus_nu_dprime"])


def alpha_one_difference(P):
    """Largest relative difference of the axisymmetric increments (drained, undrained,
    oedometric) between two anisotropic laws of equal ``alpha - nu''`` (remark 5)."""
    an = EvesqueAnisotropic()
    base = dict(an.default_params(), **{k: P[k] for k in P if k in an.parameter_names()}, nu_prime=0.22)
    a = dict(base, alpha=1.0, nu_dprime=0.25)
    b = dict(base, alpha=1.3, nu_dprime=0.55)
    worst = 0.0
    for stage in (st.drained_triaxial(1e-3, "eps1 >= 1"), st.undrained(1e-3, "eps1 >= 1"), st.oedometric(1.0, "sig1 >= 1e9")):
        for sigma in ((100.0, 100.0, 100.0), (180.0, 100.0, 100.0), (250.0, 90.0, 90.0)):
            za = jnp.concatenate(response(an, a, stage, jnp.asarray(sigma), 1.75)[:2])
            zb = jnp.concatenate(response(an, b, stage, jnp.asarray(sigma), 1.75)[:2])
            worst = max(worst, float(jnp.max(jnp.abs(za - zb)) / jnp.max(jnp.abs(za))))
    return worst


def camclay_undrained_turns(mcc, occ, Pc, ocrs=(1.5, 6.0)):
    """Undrained paths of MCC and OCC from over-consolidated states (wet: OCR below the
    critical ratio of the yield curve, 2 for MCC and e for OCC; dry above it)."""
    out = []
    prog = st.program(st.undrained(1e-3, "eps1 >= 0.3", branch="through"))
    for name, law_c, wet_below in (("MCC", mcc, 2.0), ("OCC", occ, float(np.e))):
        for OCR in ocrs:
            s0 = law_c.initial_state(Pc, p=100.0, OCR=OCR)
            c = check(simulate(law_c, Pc, prog, s0), prog).columns()
            elastic = c["zone"] == 0
            kept = bool(np.max(np.abs(c["p"][elastic] - 100.0)) < 1e-6)
            wet = OCR < wet_below
            turned = (c["p"][-1] < 100.0 - 1.0) if wet else (c["p"][-1] > 100.0 + 1.0)
            on_csl = abs(c["eta"][-1] / float(Pc["M"]) - 1) < 1e-3
            out.append(dict(law=name, OCR=OCR, wet=wet, p0=100.0, p_end=float(c["p"][-1]),
                            eta_end=float(c["eta"][-1]), as_claimed=bool(kept and turned and on_csl)))
    return out


def camclay_elastic_oedometric_slope(law_c, Pc, OCR=4.0):
    """``dq/dp`` of the oedometric response inside the yield surface."""
    s0 = law_c.initial_state(Pc, p=100.0, OCR=OCR)
    dsig, _, _, _ = response(law_c, Pc, st.oedometric(1.0, "sig1 >= 1e9"), s0.sigma, s0.v, s0.x)
    return float((dsig[0] - dsig[2]) / jnp.mean(dsig))


def _eta_rowe(b, M):
    """Critical ``q/p`` at Lode parameter ``b`` where ``s1/s3 = 1 + M``: ``3 M sqrt(1 - b + b^2)/(3 + M (1 + b))``."""
    return 3.0 * M * np.sqrt(1.0 - b + b * b) / (3.0 + M * (1.0 + b))


def _hvorslev_rows(rows, hr, law, P, M, M2):
    """The Hvorslev-Roscoe claims, from :func:`~granjax.paper._hvorslev.hvorslev_roscoe`'s summary."""
    cs = hr["critical_state"]
    dense = [p for p in hr["paths"] if p["kind"] == "drained" and p["side"] == "dense"]
    closed = hr["drained_arrival_closed_form"]["slope_pcs_dv_dp"]
    slopes = [p["arrival"][2] / p["arrival"][0] for p in dense]
    worst = max(slopes, key=lambda s: abs(s - closed))
    e0s = ", ".join(f"{p['e0']:.2f}" for p in dense)
    test = "tests/test_hvorslev.py::"
    _row(rows, "hvorslev_drained_arrival", "dense drained paths reach the critical state along one direction, "
         "p_cs dv/dp of the arrival (every dense e0) against the slow eigenvector of the flow linearised there",
         "trajectories arriving at a critical state", closed, worst, 1e-2,
         [test + "test_dense_drained_paths_arrive_along_the_slow_eigenvector"], relative=True,
         note=f"e0 = {e0s} at s3 = {cs['s3']:g} kPa")
    planes = {p["kind"]: p["plane_limit"] for p in hr["paths"] if p.get("plane_limit")}
    _row(rows, "hvorslev_one_plane", "drained, undrained and constant-p arrivals at one critical state lie in one "
         "plane: det of their unit directions in (p/p_cs, q/p_cs, v), integrated, against the closed forms",
         "Hvorslev's and Roscoe's surfaces: one tangent plane at the critical state",
         hr["arrival_triple_product_closed_form"], hr["arrival_triple_product"], 2e-3,
         [test + "test_arrivals_at_one_critical_state_are_not_coplanar"],
         note="NOT REPRODUCED: the arrivals are not coplanar (det = "
         f"{hr['arrival_triple_product']:.3f}; one tangent plane needs 0). The incremental plane's limit depends on "
         "the approach, normals " + ", ".join(f"{k} ({', '.join(f'{c:.3f}' for c in n)})" for k, n in planes.items())
         + "; at the critical state itself the zone is singular (E = 0, nu = 1/2) and allows dq = 0 only. The "
         "'uniquely defined' matrix of the paper's argument does not exist there.")
    loose = [p for p in hr["paths"] if p["side"] == "loose"]
    drained_loose = next(p for p in loose if p["kind"] == "drained")
    no_res = drained_end(law, dict(P, k_res=0.0), s3=cs["s3"], e0=drained_loose["e0"], eps1=1.5)
    _row(rows, "hvorslev_loose_side", "loose drained paths end on the characteristic line, eta = M'' (and above "
         "the critical state line)", "loose paths arrive at the critical state from the other side", M2,
         drained_loose["eta_end"], 1e-6, [test + "test_loose_paths_stop_on_the_characteristic_line"],
         note="NOT REPRODUCED: loose paths stop on q = M'' p above the critical state line ("
         + ", ".join(f"{p['label']}: psi = {p['psi_end']:+.4f}" for p in loose) + "). Rowe's nu depends on the "
         "stress ratio only, so contraction ends at s1/s3 = 1 + M whatever the density, and the loose residual "
         "stiffness k_res (which lets loose undrained samples reach the line) carries a drained sample there "
         f"before psi = 0. With k_res = 0 the drained path tracks the knee below 1 + M and arrives (psi = "
         f"{no_res['psi']:+.1e} at eps1 = {no_res['eps1']:g}), at the price of the undrained stall below the line.")
    state_law = EvesqueIsotropic(nu_law=StateRowe())
    end = drained_end(state_law, state_law.default_params(), s3=cs["s3"], e0=drained_loose["e0"])
    _row(rows, "hvorslev_loose_state_rowe", "with the state-dependent zero-dilatancy ratio (nu-law state_rowe, "
         f"m_d = {state_law.default_params()['m_d']:g}) the same loose drained sample reaches the critical state: psi "
         f"at eps1 = {end['eps1']:g}", "loose paths arrive at the critical state", 0.0, end["psi"], 2e-3,
         ["tests/test_state_dilatancy.py::test_loose_drained_sample_reaches_the_critical_state"],
         note=f"granjax's option, not the paper's law: psi = {end['psi']:+.5f}, eta = {end['eta']:.4f} "
         f"(Rowe: psi = {drained_loose['psi_end']:+.4f})")
    tt, ts = hr["true_triaxial"], hr["true_triaxial_state"]
    _row(rows, "hvorslev_true_triaxial", "three independent increments: at one (p, q, v) the plane depends on the "
         "Lode parameter b; critical q/p at b = 0.5 from the law's characteristic ratio against Rowe's "
         "s1/s3 = 1 + M", "the notion is limited to axisymmetric problems",
         _eta_rowe(tt[-1]["b"], M), tt[-1]["eta_critical"], 1e-12, [test + "test_true_triaxial_planes_depend_on_b"],
         note=f"REPRODUCED: at (p, q, v) = ({ts['p']:.4g}, {ts['q']:.4g}, {ts['v']:.4f}) the "
         "slope p_cs dv/dp of the plane is " + ", ".join(f"{t['slope_pcs_dv_dp']:.4f} (b = {t['b']:g})" for t in tt)
         + "; the critical ratio q/p is " + ", ".join(f"{t['eta_critical']:.3f}" for t in tt)
         + ": a fourth variable (b) decides the plane and the critical state.")


def claims(log=print):
    """Every claim recomputed: ``(rows, comparison, hvorslev, figure_data)``.

    ``rows``: one dict per claim (``claims.json``); ``comparison``: the appendix's
    incremental model against Cam-clay, path by path; ``hvorslev``: the Hvorslev-Roscoe
    analysis; ``figure_data``: the curves the figures draw (:mod:`._figures`), computed
    here once."""
    import time

    t_start = time.perf_counter()

    def lap(what):
        log(f"  [{time.perf_counter() - t_start:6.1f} s] {what}")
        release_if_near_map_limit()  # many programs in one process (granjax/_cache.py)

    rows, comparison, data = [], [], {}
    law = EvesqueIsotropic()
    P = law.default_params()
    M = P["M"]
    M2 = float(M_triaxial(M))
    drained = st.drained_triaxial(1e-3, "eps1 >= 0.25")

    # --- contraction at the origin and Eq. 3's sign ------------------------------------
    dil = [_dilatancy(law, P, drained, [s3] * 3, 1 + e) for s3 in (20.0, 100.0, 400.0) for e in (0.65, 0.80, 0.98)]
    worst = max(dil, key=lambda d: abs(d - M / (1 + M)))
    _row(rows, "origin_contraction", "drained test at constant s3 contracts at the isotropic origin, the same for every s3 and density",
         "points i, v: depsv/deps1 = M/(1+M) at q = 0", M / (1 + M), worst, 1e-12,
         ["tests/test_claims.py::test_contraction_at_origin_is_M_over_1_plus_M"])
    nu_printed = 1.0 - 1.0 / (2.0 * (1.0 + M))  # Eq. 3 as printed at s1 = s2
    _row(rows, "eq3_sign_slip", "Eq. 3 as printed, nu = 1 - s1/(2(1+M) s2), at the origin",
         "Eq. 3 (printed)", -M / (1 + M), 1.0 - 2.0 * nu_printed, 1e-12,
         ["tests/test_claims.py::test_contraction_at_origin_is_M_over_1_plus_M"],
         note="SLIP: the printed Eq. 3 flips the sign of K; it would make the sample DILATE at the origin "
         f"(depsv/deps1 = {1 - 2 * nu_printed:+.4f}), contradicting point i, and misses Jaky's K0. granjax uses "
         "the sign-consistent nu = s1/(2(1+M) s3), which gives the contraction of the row above.")

    lap("origin")
    # --- characteristic state -----------------------------------------------------------
    s3 = 100.0
    d_char = _dilatancy(law, P, drained, [s3 * (1 + M), s3, s3], 1.8)
    _row(rows, "characteristic_state", "drained: depsv = 0 exactly where s1/s3 = 1+M (q = M s3, eta = M'')",
         "characteristic state, nu = 1/2", 0.0, d_char, 1e-12, ["tests/test_claims.py::test_characteristic_state_zero_volume_change"])

    # --- undrained, isotropic: Fig. 2 --------------------------------------------------
    bif, curves = {}, {}
    for e0 in (0.70, 0.75):
        for branch in ("characteristic", "through"):
            prog = st.program(st.undrained(1e-3, "eps1 >= 0.05", branch=branch))
            c = check(simulate(law, P, prog, initial_state(p=100.0, e=e0)), prog).columns()
            curves[(e0, branch)] = c
            if branch == "characteristic":
                pre = c["branch"] == 0
                bif[e0] = dict(dp=float(np.max(np.abs(c["p"][pre] - 100.0))), eta=float(c["eta"][pre][-1]),
                               p_end=float(c["p"][-1]), on_line=float(np.max(np.abs(c["eta"][~pre] - M2))))
    data["fig2_undrained.png"] = {"curves": curves, "M2": M2}
    b = bif[0.70]
    _row(rows, "undrained_vertical", "undrained (isotropic law): dp = 0 before the characteristic line",
         "dp = 0 until eta = M''", 0.0, max(v["dp"] for v in bif.values()), 1e-8,
         ["tests/test_claims.py::test_undrained_vertical_then_characteristic_line"])
    _row(rows, "undrained_bifurcation", "the bifurcation (singular mixed system) is at eta = M''",
         "transcritical bifurcation at q = M'' p", M2, b["eta"], 1e-6, ["tests/test_claims.py::test_undrained_vertical_then_characteristic_line"])
    _row(rows, "undrained_characteristic_line", "after it, the path follows q = M s3 (eta = M'') with p rising",
         "follow the characteristic line", 0.0, max(v["on_line"] for v in bif.values()), 1e-8,
         ["tests/test_claims.py::test_undrained_vertical_then_characteristic_line"], note=f"p: 100 -> {b['p_end']:.0f} kPa by eps1 = 5 % (e0 = 0.70)")
    en = branch_dissipation(curves[(0.70, "characteristic")], curves[(0.70, "through")])
    _row(rows, "branch_dissipation", "work past the singular point over d_eps1 = 0.002 (e0 = 0.70), characteristic "
         "minus dp = 0 branch (kPa): integral sigma.deps against integral q deps1",
         "the characteristic branch dissipates less than the one at dp = 0", en["q_difference"], en["difference"], 1e-3,
         ["tests/test_claims.py::test_branch_dissipation_past_the_singular_point"], relative=True,
         note=f"NOT REPRODUCED: with eps_v = 0 both branches strain alike, deps = (1, -1/2, -1/2) deps1, so the "
         f"work rate is q deps1 and the characteristic branch, where q rises with p, takes more: "
         f"{en['work_characteristic']:.4f} against {en['work_through']:.4f} kPa (Rowe's D = M s3 deps1 too: s3 "
         "rises on it, falls at dp = 0). The rule, not least dissipation, selects the branch.")

    lap("undrained")
    # --- oedometric K0 and Jaky ----------------------------------------------------------
    oedo = st.program(st.oedometric(1.0, "sig1 >= 10000"))
    phis = (25.0, 30.0, 35.0, 40.0)
    K0s = {}
    for phi in phis:
        Pm = dict(P, M=float(rowe_M_from_phi(phi)))
        tr = check(simulate(law, Pm, oedo, initial_state(p=100.0, e=0.8)), oedo)
        K0s[phi] = float(tr.final("sig3") / tr.final("sig1"))
    _row(rows, "K0_phi30", "oedometric K0 = s3/s1 with the Rowe law, M = 2 (phi = 30°), at s1 = 100 s1,0",
         "Eq. 9: K0 = 0.5 = 1 - sin 30°", 0.5, K0s[30.0], 1e-4, ["tests/test_claims.py::test_oedometric_K0"])
    worst_phi = max(phis, key=lambda f: abs(K0s[f] - float(oedometric_K0_rowe(rowe_M_from_phi(f)))))
    _row(rows, "K0_general", f"oedometric K0 for other phi (worst of {', '.join(f'{p:g}°' for p in phis)}: {worst_phi:g}°)",
         "K0 = (1+sqrt(9+8M))/(4(1+M))", float(oedometric_K0_rowe(rowe_M_from_phi(worst_phi))), K0s[worst_phi], 1e-4,
         ["tests/test_claims.py::test_oedometric_K0"])
    for phi, paper in ((35.0, 0.442), (40.0, 0.3885)):
        _row(rows, f"K0_paper_{phi:.0f}",
             f"closed-form K0 at phi = {phi:g}° (from the corrected derivation: the paper itself "
             "states only K0 ~ 1 - sin phi)",
             f"K0 = {paper} (close to Jaky 1 - sin phi = {1 - np.sin(np.deg2rad(phi)):.4f})", paper,
             float(oedometric_K0_rowe(rowe_M_from_phi(phi))), 6e-4, ["tests/test_claims.py::test_K0_near_jaky"],
             note="SLIP (Eq. 3's sign): the paper states only K0 ~ 1 - sin phi; this value is the closed form "
                  "of the derivation with the sign corrected, within "
                  f"{abs(paper / (1 - np.sin(np.deg2rad(phi))) - 1) * 100:.1f} % of Jaky's")
    grid = np.linspace(20, 45, 101)
    data["k0_jaky.png"] = {"phi": grid, "rowe": np.array([float(oedometric_K0_rowe(rowe_M_from_phi(f))) for f in grid]),
                           "simulated": dict(K0s)}

    lap("K0")
    remarks(rows, P)
    lap("remarks 1-5")
    # --- anisotropic undrained slope (Eq. 7) ---------------------------------------------
    an = EvesqueAnisotropic(stiffness=PowerStiffness())
    Pa = dict(an.default_params(), alpha=1.0, nu_prime=0.30, nu_dprime=0.28)
    ust = st.undrained(1e-4, "eps1 >= 0.002")
    sig = jnp.array([130.0, 100.0, 100.0])
    dsig, _, _, _ = response(an, Pa, ust, sig, 1.8)
    slope = float((dsig[0] - dsig[2]) / (dsig.sum() / 3))
    nu = float(an.nu(Pa, sig))
    a = 1.0 - 0.30 - 0.28
    printed = -3 * (1 + 1.0 - 2 * nu - 0.30 - 0.28) / (2 * (1 - 1.0 - 2 * nu + 0.30 + 0.28))
    _row(rows, "aniso_undrained_slope", "anisotropic law, undrained slope dq/dp before the characteristic line "
         "(alpha = 1, nu' = 0.30, nu'' = 0.28, at s1/s3 = 1.3)",
         f"Eq. 7 (printed) gives {printed:.4f}", float(undrained_slope_anisotropic(nu, 0.30, 0.28, 1.0)), slope, 1e-9,
         ["tests/test_claims.py::test_anisotropic_undrained_slope"], relative=True,
         note="SLIP: the printed Eq. 7 does not follow from Eq. 4; granjax derives dq/dp from Eq. 1: "
         f"3 dp[(1-2nu) + 2(alpha-nu'-nu'')] + 2 dq[(1-2nu) - (alpha-nu'-nu'')] = 0 (alpha-nu'-nu'' = {a:.2f}).")

    # --- Cam-clay ---------------------------------------------------------------------------
    mcc, occ = CamClay(variant="modified"), CamClay(variant="original")
    Pc = mcc.default_params()  # M = 1.2 = M'' of the Evesque law above
    eta_m = {}
    for variant, law_c, Mc in (("modified", mcc, 1.2), ("original", occ, 1.8)):
        Pk = dict(Pc, M=Mc, kappa=1e-3 * Pc["lam"])
        tr = check(simulate(law_c, Pk, st.program(st.oedometric(10.0, "sig1 >= 1e5")), law_c.initial_state(Pk, p=100.0),
                            Options(max_steps=20_000)))
        eta_m[variant] = float(tr.final("eta"))
    lim = float(camclay_oedometric_eta_limit(1.2, "modified"))
    _row(rows, "mcc_oedometric", "MCC oedometric eta as kappa/lam -> 0 (computed at kappa/lam = 1e-3), M = 1.2",
         "appendix: eta = M'' - 1, K0 ~ 0.82", lim, eta_m["modified"], 5e-3,
         ["tests/test_camclay.py::test_oedometric_stress_ratio", "tests/test_camclay.py::test_oedometric_limit_is_approached_linearly_in_kappa_over_lam"],
         relative=True,
         note=f"SLIP: the appendix drops the 2/3 in deps_q = 2/3 (deps1 - deps3); with it MCC gives "
         f"eta = (-3+sqrt(9+4M^2))/2 = {lim:.4f}, K0 = (3-eta)/(3+2eta) = {(3 - lim) / (3 + 2 * lim):.3f}, "
         f"not the printed 0.82 (eta = 0.2); original Cam-clay gives eta = M - 3/2 (M > 3/2).")
    _row(rows, "occ_oedometric", "OCC oedometric eta as kappa/lam -> 0 (kappa/lam = 1e-3), M = 1.8",
         "appendix (corrected): eta = M - 3/2", 0.3, eta_m["original"], 5e-3,
         ["tests/test_camclay.py::test_oedometric_stress_ratio"], relative=True)
    tr = check(simulate(mcc, Pc, st.program(st.undrained(1e-3, "eps1 >= 0.3")), mcc.initial_state(Pc, p=200.0)))
    c = tr.columns()
    pred = 200.0 * (1.44 / (1.44 + c["eta"] ** 2)) ** (1 - Pc["kappa"] / Pc["lam"])
    _row(rows, "mcc_undrained_nc", "MCC undrained, normally consolidated: p/p0 = (M^2/(M^2+eta^2))^(1-kappa/lam)",
         "closed form", 0.0, float(np.max(np.abs(c["p"] / pred - 1))), 1e-6,
         ["tests/test_camclay.py::test_mcc_undrained_normally_consolidated_closed_form"])

    lap("camclay claims")
    # Fig. 4a-c: drained, undrained, oedometric Cam-clay paths
    csl_err, fig4 = 0.0, {"drained": [], "undrained": [], "oedometric": []}
    for variant, law_c in (("MCC", mcc), ("OCC", occ)):
        for OCR in (1.0, 2.0, 8.0):
            c = check(simulate(law_c, Pc, st.program(st.drained_triaxial(1e-3, "eps1 >= 1.0")),
                               law_c.initial_state(Pc, p=100.0, OCR=OCR))).columns()
            csl_err = max(csl_err, abs(c["eta"][-1] / 1.2 - 1),
                          abs(c["v"][-1] - (Pc["Gamma"] - Pc["lam"] * np.log(c["p"][-1] / Pc["p_ref"]))))
            fig4["drained"].append((variant, f"OCR {OCR:g}", c))
        for p0 in (100.0, 300.0):
            c = check(simulate(law_c, Pc, st.program(st.undrained(1e-3, "eps1 >= 0.3", branch="through")),
                               law_c.initial_state(Pc, p=p0))).columns()
            fig4["undrained"].append((variant, f"p0 = {p0:g}", c))
        if variant == "MCC":  # OCC at M = 1.2 < 3/2 has no oedometric ray: the path sits at its vertex q = 0
            c = check(simulate(law_c, Pc, st.program(st.oedometric(10.0, "sig1 >= 5000")),
                               law_c.initial_state(Pc, p=100.0))).columns()
            fig4["oedometric"].append((variant, "", c))
    _row(rows, "camclay_critical_state", "drained MCC and OCC from OCR 1, 2, 8 end on eta = M and v = Gamma - lam ln(p/p_ref)",
         "critical state line", 0.0, csl_err, 1e-4, ["tests/test_camclay.py::test_drained_reaches_critical_state_line"])
    # appendix: over-consolidated undrained paths turn left on the wet (loose) side of the
    # yield curve, right on the dry (dense) side, and end on the critical state line
    turns = camclay_undrained_turns(mcc, occ, Pc)
    _row(rows, "camclay_undrained_oc_turns",
         "MCC and OCC undrained from OCR 1.5 (wet) and 6 (dry): share of the four paths that keep p until yield, "
         "then lose p (wet) or gain p (dry), and end at eta = M",
         "appendix: the undrained path turns left when loose, right when dense, on the yield curve", 1.0,
         float(np.mean([t["as_claimed"] for t in turns])), 0.0,
         ["tests/test_camclay.py::test_overconsolidated_undrained_paths_turn_left_wet_right_dry"],
         note="; ".join(f"{t['law']} OCR {t['OCR']:g}: p {t['p0']:.0f} -> {t['p_end']:.0f} kPa" for t in turns))
    # appendix: the initial (elastic) oedometric stress path, dq/dp = 3 (1 - 2 nu) / (1 + nu)
    slope = camclay_elastic_oedometric_slope(mcc, Pc)
    nu_e = float(Pc["nu_e"])
    _row(rows, "camclay_elastic_oedometric_slope", "Cam-clay inside the yield surface (OCR 4), oedometric dq/dp",
         "appendix: the elastic oedometric slope 3(1 - 2 nu)/(1 + nu)", 3 * (1 - 2 * nu_e) / (1 + nu_e), slope, 1e-10,
         ["tests/test_camclay.py::test_elastic_oedometric_slope"], relative=True)
    data["fig4_camclay.png"] = fig4

    lap("fig 4")
    # --- the appendix's comparison, as numbers -----------------------------------------
    s0 = jnp.array([100.0, 100.0, 100.0])
    for name, law_x, Px in (("evesque (M = 2, e0 = 0.80)", law, P), ("modified Cam-clay (M = 1.2, NC)", mcc, Pc),
                            ("original Cam-clay (M = 1.2, NC)", occ, Pc)):
        st0 = initial_state(p=100.0, v=1.8) if law_x is law else law_x.initial_state(Pc, p=100.0)
        dsig, deps, _, _ = response(law_x, Px, drained, s0, st0.v, st0.x)
        und = st.program(st.undrained(1e-3, "eps1 >= 0.05", branch="characteristic"))
        cu = check(simulate(law_x, Px, und, st0)).columns()
        co = simulate(law_x, Px, oedo, st0)
        comparison.append(dict(
            model=name,
            drained_initial_dq_deps1_kPa=float((dsig[0] - dsig[2]) / deps[0]),
            drained_initial_dilatancy=float(deps.sum() / deps[0]),
            undrained_bifurcation=bool(np.any(cu["branch"] == 1)),
            undrained_eta_at_bifurcation=float(cu["eta"][cu["branch"] == 0][-1]) if np.any(cu["branch"] == 1) else None,
            undrained_p_end_over_p0=float(cu["p"][-1] / 100.0),
            # OCC at M = 1.2 < 3/2 has no oedometric ray (its path sits at the vertex q = 0)
            oedometric_K0=float(co.final("sig3") / co.final("sig1")) if bool(co.ok()) else None,
        ))

    lap("comparison")
    # --- Hvorslev-Roscoe: how trajectories arrive at one critical state -----------------
    hr, hr_curves = hvorslev_roscoe(law, P)
    _hvorslev_rows(rows, hr, law, P, M, M2)
    data["hvorslev_roscoe.png"] = {"hr": hr, "curves": hr_curves, "params": P}
    lap("Hvorslev-Roscoe")
    return rows, comparison, hr, data


def paper(outdir="granjax-paper", log=print):
    """Run every claim, write ``claims.json``, ``comparison.json`` and the figures."""
    from ._figures import draw

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    rows, comparison, hr, data = claims(log=log)
    figs = draw(data, out)
    counts = verdict_counts(rows)
    write_json({"claims": rows, "all_passed": all(r["passed"] for r in rows), "counts": counts,
                "verdicts": VERDICTS}, out / "claims.json")
    write_json({"comparison": comparison, "hvorslev_roscoe": hr}, out / "comparison.json")
    w = max(len(r["id"]) for r in rows)
    log(f"{'claim':<{w}}  {'expected':>12}  {'computed':>14}  {'tol':>7}  check  paper's claim")
    for r in rows:
        log(f"{r['id']:<{w}}  {r['expected']:12.6g}  {r['computed']:14.8g}  {r['tolerance']:7.0e}  "
            f"{'pass ' if r['passed'] else 'FAIL '}  {r['verdict'].replace('_', ' ')}")
        if r["note"]:
            log(f"{'':<{w}}  {r['note']}")
    log("\nincremental model vs Cam-clay:")
    for c in comparison:
        log("  " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in c.items()))
    log(f"\ngranjax's checks: {counts['checks_passed']} of {counts['checks']} passed. The paper's claims: "
        f"{counts['reproduced']} reproduced, {counts['corrected']} reproduced after a correction, "
        f"{counts['not_reproduced']} not reproduced; {counts['extension']} row(s) on granjax's extension.")
    log(f"wrote {out}/ (claims.json, comparison.json, {', '.join(figs)})")
    return rows
