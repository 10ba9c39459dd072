"""The paper's claims as data: one :class:`Claim` per row of ``claims.json``, each with
what it states, what the paper states, its tolerance, the tests that compute the same
thing, its verdict, and the computation of its expected and computed values (from the
shared simulations of :class:`~._runs.Runs`)."""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import jax.numpy as jnp
import numpy as np

from .._conventions import rowe_M_from_phi
from ..laws import (
    BrokenRowe,
    EvesqueAnisotropic,
    EvesqueInducedAnisotropy,
    EvesqueIsotropic,
    PowerNu,
    PowerStiffness,
    StateRowe,
    camclay_oedometric_eta_limit,
    oedometric_K0_rowe,
    undrained_slope_anisotropic,
)
from .. import driver as st
from ..driver import check, response, simulate
from ._hvorslev import drained_end
from ._runs import (
    K0_PHIS,
    Runs,
    alpha_one_difference,
    branch_dissipation,
    camclay_elastic_oedometric_slope,
    camclay_undrained_turns,
    dilatancy,
    eta_rowe,
    nu_of_ratio,
    oedometric_K0,
    oedometric_K0_fixed_point,
)

#: What a row says of the paper's claim, apart from whether granjax's own check passed
#: (``passed``): the check of a claim that is not reproduced passes when granjax computes
#: what the note says instead.
VERDICTS = {
    "reproduced": "the paper's claim holds as printed",
    "corrected": "the claim holds once a slip of the printed paper is corrected (the note says which)",
    "not_reproduced": "the claim does not hold for the paper's law; the check asserts what holds instead",
    "extension": "not a claim of the paper: what granjax's extension of the law does on the same question",
}


class Outcome(NamedTuple):
    """What a claim's computation gives: the expected and computed values, a note, and the
    values that complete the claim's and the paper's texts (their ``{name}`` fields)."""

    expected: float
    computed: float
    note: str = ""
    fields: dict = {}


@dataclasses.dataclass(frozen=True)
class Claim:
    """One row of ``claims.json``: ``claim`` (what granjax computes) and ``paper`` (what
    the paper states) may hold ``{name}`` fields that the outcome fills."""

    id: str
    section: str
    claim: str
    paper: str
    tolerance: float
    backed_by: tuple
    compute: Callable[[Runs], Outcome]
    relative: bool = False
    verdict: str = "reproduced"

    def row(self, runs: Runs) -> dict:
        """The row: the computation run, its error against the tolerance."""
        out = self.compute(runs)
        err = abs(out.computed - out.expected) / (abs(out.expected) if self.relative else 1.0)
        fill = (lambda s: s.format(**out.fields)) if out.fields else (lambda s: s)
        return dict(
            id=self.id, claim=fill(self.claim), paper=fill(self.paper), expected=float(out.expected),
            computed=float(out.computed), tolerance=float(self.tolerance), relative=self.relative, error=float(err),
            passed=bool(err <= self.tolerance), verdict=self.verdict, verdict_meaning=VERDICTS[self.verdict],
            backed_by=list(self.backed_by), note=out.note,
        )


#: Every claim, in the order of ``claims.json``.
CLAIMS: list[Claim] = []


def claim(id, section, text, paper, tolerance, *backed_by, relative=False, verdict="reproduced"):
    """Register the decorated computation as the claim ``id`` (in order)."""
    def add(compute):
        CLAIMS.append(Claim(id, section, text, paper, tolerance, tuple(backed_by), compute, relative, verdict))
        return compute

    return add


CLAIMS_TEST = "tests/test_claims.py::"
CAMCLAY_TEST = "tests/test_camclay.py::"
HVORSLEV_TEST = "tests/test_hvorslev.py::"


# --- contraction at the origin and Eq. 3's sign ------------------------------------------
@claim("origin_contraction", "origin",
       "drained test at constant s3 contracts at the isotropic origin, the same for every s3 and density",
       "points i, v: depsv/deps1 = M/(1+M) at q = 0", 1e-12,
       CLAIMS_TEST + "test_contraction_at_origin_is_M_over_1_plus_M")
def _origin(r):
    dil = [dilatancy(r.law, r.P, r.drained, [s3] * 3, 1 + e) for s3 in (20.0, 100.0, 400.0) for e in (0.65, 0.80, 0.98)]
    return Outcome(r.M / (1 + r.M), max(dil, key=lambda d: abs(d - r.M / (1 + r.M))))


@claim("eq3_sign_slip", "origin", "Eq. 3 as printed, nu = 1 - s1/(2(1+M) s2), at the origin", "Eq. 3 (printed)",
       1e-12, CLAIMS_TEST + "test_contraction_at_origin_is_M_over_1_plus_M", verdict="corrected")
def _eq3(r):
    nu_printed = 1.0 - 1.0 / (2.0 * (1.0 + r.M))  # Eq. 3 as printed at s1 = s2
    return Outcome(-r.M / (1 + r.M), 1.0 - 2.0 * nu_printed, note=(
        "SLIP: the printed Eq. 3 flips the sign of K; it would make the sample DILATE at the origin "
        f"(depsv/deps1 = {1 - 2 * nu_printed:+.4f}), contradicting point i, and misses Jaky's K0. granjax uses "
        "the sign-consistent nu = s1/(2(1+M) s3), which gives the contraction of the row above."))


# --- characteristic state and the undrained path (Fig. 2) ----------------------------------
@claim("characteristic_state", "undrained", "drained: depsv = 0 exactly where s1/s3 = 1+M (q = M s3, eta = M'')",
       "characteristic state, nu = 1/2", 1e-12, CLAIMS_TEST + "test_characteristic_state_zero_volume_change")
def _characteristic(r):
    return Outcome(0.0, dilatancy(r.law, r.P, r.drained, [100.0 * (1 + r.M), 100.0, 100.0], 1.8))


_UNDRAINED_TEST = CLAIMS_TEST + "test_undrained_vertical_then_characteristic_line"


@claim("undrained_vertical", "undrained", "undrained (isotropic law): dp = 0 before the characteristic line",
       "dp = 0 until eta = M''", 1e-8, _UNDRAINED_TEST)
def _vertical(r):
    return Outcome(0.0, max(v["dp"] for v in r.undrained[1].values()))


@claim("undrained_bifurcation", "undrained", "the bifurcation (singular mixed system) is at eta = M''",
       "transcritical bifurcation at q = M'' p", 1e-6, _UNDRAINED_TEST)
def _bifurcation(r):
    return Outcome(r.M2, r.undrained[1][0.70]["eta"])


@claim("undrained_characteristic_line", "undrained", "after it, the path follows q = M s3 (eta = M'') with p rising",
       "follow the characteristic line", 1e-8, _UNDRAINED_TEST)
def _on_line(r):
    bif = r.undrained[1]
    return Outcome(0.0, max(v["on_line"] for v in bif.values()),
                   note=f"p: 100 -> {bif[0.70]['p_end']:.0f} kPa by eps1 = 5 % (e0 = 0.70)")


@claim("branch_dissipation", "undrained", "work past the singular point over d_eps1 = 0.002 (e0 = 0.70), "
       "characteristic minus dp = 0 branch (kPa): integral sigma.deps against integral q deps1",
       "the characteristic branch dissipates less than the one at dp = 0", 1e-3,
       CLAIMS_TEST + "test_branch_dissipation_past_the_singular_point", relative=True, verdict="not_reproduced")
def _dissipation(r):
    curves = r.undrained[0]
    en = branch_dissipation(curves[(0.70, "characteristic")], curves[(0.70, "through")])
    return Outcome(en["q_difference"], en["difference"], note=(
        "NOT REPRODUCED: with eps_v = 0 both branches strain alike, deps = (1, -1/2, -1/2) deps1, so the "
        "work rate is q deps1 and the characteristic branch, where q rises with p, takes more: "
        f"{en['work_characteristic']:.4f} against {en['work_through']:.4f} kPa (Rowe's D = M s3 deps1 too: s3 "
        "rises on it, falls at dp = 0). The rule, not least dissipation, selects the branch."))


# --- oedometric K0 and Jaky ------------------------------------------------------------------
_K0_TEST = CLAIMS_TEST + "test_oedometric_K0"


@claim("K0_phi30", "K0", "oedometric K0 = s3/s1 with the Rowe law, M = 2 (phi = 30°), at s1 = 100 s1,0",
       "Eq. 9: K0 = 0.5 = 1 - sin 30°", 1e-4, _K0_TEST)
def _k0_30(r):
    return Outcome(0.5, r.K0s[30.0])


@claim("K0_general", "K0", "oedometric K0 for other phi (worst of {phis}: {worst:g}°)",
       "K0 = (1+sqrt(9+8M))/(4(1+M))", 1e-4, _K0_TEST)
def _k0_general(r):
    rowe = {phi: float(oedometric_K0_rowe(rowe_M_from_phi(phi))) for phi in K0_PHIS}
    worst = max(K0_PHIS, key=lambda f: abs(r.K0s[f] - rowe[f]))
    return Outcome(rowe[worst], r.K0s[worst], fields=dict(phis=", ".join(f"{p:g}°" for p in K0_PHIS), worst=worst))


def _k0_paper(phi, paper):
    jaky = 1 - np.sin(np.deg2rad(phi))

    @claim(f"K0_paper_{phi:.0f}", "K0", f"closed-form K0 at phi = {phi:g}° (from the corrected derivation: the "
           "paper itself states only K0 ~ 1 - sin phi)", f"K0 = {paper} (close to Jaky 1 - sin phi = {jaky:.4f})",
           6e-4, CLAIMS_TEST + "test_K0_near_jaky", verdict="corrected")
    def _k0(r):
        return Outcome(paper, float(oedometric_K0_rowe(rowe_M_from_phi(phi))), note=(
            "SLIP (Eq. 3's sign): the paper states only K0 ~ 1 - sin phi; this value is the closed form "
            f"of the derivation with the sign corrected, within {abs(paper / jaky - 1) * 100:.1f} % of Jaky's"))


_k0_paper(35.0, 0.442)
_k0_paper(40.0, 0.3885)


# --- the paper's remarks 1-5 on the oedometric K0 and the anisotropic response ----------------
@claim("remark1_K0_power", "remarks 1-5", "a non-Rowe nu-law (power) has its own asymptotic oedometric K0",
       "remark 1: K0 exists for any nu = g(s3/s1), the fixed point of Eq. 9", 1e-3,
       CLAIMS_TEST + "test_remark1_any_nu_law_has_an_oedometric_asymptote")
def _remark1(r):
    law = EvesqueIsotropic(nu_law=PowerNu())
    Pr = dict(law.default_params(), **{k: v for k, v in r.P.items() if k in law.parameter_names()},
              beta_lo=1.6, beta_hi=1.6)
    return Outcome(oedometric_K0_fixed_point(nu_of_ratio(law, Pr)), oedometric_K0(law, Pr),
                   note=f"Rowe's K0 is {float(oedometric_K0_rowe(r.P['M'])):.4f}")


@claim("remark2_hostun_K0", "remarks 1-5",
       "Rowe broken above s3/s1 = 0.6 (beta_hi 0.4 and 2.5): K0 unchanged (worst deviation)",
       "remark 2: K0 stays Rowe's when Rowe holds below s3/s1 = 0.6", 1e-3,
       CLAIMS_TEST + "test_remark2_hostun_deviation_keeps_K0")
def _remark2(r):
    law = EvesqueIsotropic(nu_law=BrokenRowe())
    worst = 0.0
    for beta in (0.4, 2.5):
        Ph = dict(law.default_params(), **{k: r.P[k] for k in ("M", "E_ref", "n", "p_ref")}, beta_hi=beta, x_break=0.6)
        worst = max(worst, abs(oedometric_K0(law, Ph) - float(oedometric_K0_rowe(r.P["M"]))))
    return Outcome(0.0, worst)


@claim("remark3_anisotropic_K0", "remarks 1-5",
       "an anisotropic response with alpha - nu'' = 1 - nu (induced, delta = 0.7)",
       "remark 3: the same K0 if alpha - nu'' = 1 - nu", 1e-6,
       "tests/test_responses.py::test_induced_anisotropy_keeps_jaky_K0", relative=True)
def _remark3(r):
    ind = EvesqueInducedAnisotropy()
    return Outcome(oedometric_K0(r.law, r.P), oedometric_K0(ind, dict(ind.default_params(), delta_inf=0.7, xi0=0.001)))


_REMARK45_TEST = CLAIMS_TEST + "test_remark4_and_5_axisymmetric_tests_see_alpha_minus_nu_dprime"


@claim("remark4_dp0_means_nu_prime_is_nu", "remarks 1-5",
       "undrained dp/dq with nu'' = nu, alpha = 1: zero iff nu' = nu",
       "remark 4: dp = 0 in the first undrained stage implies nu = nu'", 1e-12, _REMARK45_TEST)
def _remark4(r):
    nu = float(r.law.nu(r.P, jnp.array([180.0, 100.0, 100.0])))
    slopes = [undrained_slope_anisotropic(nu, nu + d, nu, 1.0) for d in (0.0, 0.05)]
    return Outcome(0.0, 1.0 / float(slopes[0]), note=f"nu' = nu + 0.05 gives dq/dp = {float(slopes[1]):.3g}")


@claim("remark5_alpha_one", "remarks 1-5", "(alpha, nu'') = (1, 0.25) and (1.3, 0.55): the same drained, undrained "
       "and oedometric increments at sheared states (largest relative difference)",
       "remark 5: alpha = 1 without loss of generality", 1e-12, _REMARK45_TEST)
def _remark5(r):
    return Outcome(0.0, alpha_one_difference(r.P))


# --- the anisotropic undrained slope (Eq. 7) --------------------------------------------------
@claim("aniso_undrained_slope", "anisotropic", "anisotropic law, undrained slope dq/dp before the characteristic "
       "line (alpha = 1, nu' = 0.30, nu'' = 0.28, at s1/s3 = 1.3)", "Eq. 7 (printed) gives {printed:.4f}", 1e-9,
       CLAIMS_TEST + "test_anisotropic_undrained_slope", relative=True, verdict="corrected")
def _eq7(r):
    an = EvesqueAnisotropic(stiffness=PowerStiffness())
    Pa = dict(an.default_params(), alpha=1.0, nu_prime=0.30, nu_dprime=0.28)
    sig = jnp.array([130.0, 100.0, 100.0])
    dsig, _, _, _ = response(an, Pa, st.undrained(1e-4, "eps1 >= 0.002"), sig, 1.8)
    nu = float(an.nu(Pa, sig))
    a = 1.0 - 0.30 - 0.28
    printed = -3 * (1 + 1.0 - 2 * nu - 0.30 - 0.28) / (2 * (1 - 1.0 - 2 * nu + 0.30 + 0.28))
    return Outcome(float(undrained_slope_anisotropic(nu, 0.30, 0.28, 1.0)),
                   float((dsig[0] - dsig[2]) / (dsig.sum() / 3)), fields=dict(printed=printed), note=(
                       "SLIP: the printed Eq. 7 does not follow from Eq. 4; granjax derives dq/dp from Eq. 1: "
                       "3 dp[(1-2nu) + 2(alpha-nu'-nu'')] + 2 dq[(1-2nu) - (alpha-nu'-nu'')] = 0 "
                       f"(alpha-nu'-nu'' = {a:.2f})."))


# --- Cam-clay (the appendix) -------------------------------------------------------------------
@claim("mcc_oedometric", "Cam-clay", "MCC oedometric eta as kappa/lam -> 0 (computed at kappa/lam = 1e-3), M = 1.2",
       "appendix: eta = M'' - 1, K0 ~ 0.82", 5e-3, CAMCLAY_TEST + "test_oedometric_stress_ratio",
       CAMCLAY_TEST + "test_oedometric_limit_is_approached_linearly_in_kappa_over_lam", relative=True,
       verdict="corrected")
def _mcc_oedometric(r):
    lim = float(camclay_oedometric_eta_limit(1.2, "modified"))
    return Outcome(lim, r.camclay_oedometric_eta["modified"], note=(
        f"SLIP: the appendix drops the 2/3 in deps_q = 2/3 (deps1 - deps3); with it MCC gives "
        f"eta = (-3+sqrt(9+4M^2))/2 = {lim:.4f}, K0 = (3-eta)/(3+2eta) = {(3 - lim) / (3 + 2 * lim):.3f}, "
        f"not the printed 0.82 (eta = 0.2); original Cam-clay gives eta = M - 3/2 (M > 3/2)."))


@claim("occ_oedometric", "Cam-clay", "OCC oedometric eta as kappa/lam -> 0 (kappa/lam = 1e-3), M = 1.8",
       "appendix (corrected): eta = M - 3/2", 5e-3, CAMCLAY_TEST + "test_oedometric_stress_ratio", relative=True)
def _occ_oedometric(r):
    return Outcome(0.3, r.camclay_oedometric_eta["original"])


@claim("mcc_undrained_nc", "Cam-clay",
       "MCC undrained, normally consolidated: p/p0 = (M^2/(M^2+eta^2))^(1-kappa/lam)", "closed form", 1e-6,
       CAMCLAY_TEST + "test_mcc_undrained_normally_consolidated_closed_form")
def _mcc_undrained(r):
    Pc = r.Pc
    c = check(simulate(r.mcc, Pc, st.program(st.undrained(1e-3, "eps1 >= 0.3")), r.mcc.initial_state(Pc, p=200.0))
              ).columns()
    pred = 200.0 * (1.44 / (1.44 + c["eta"] ** 2)) ** (1 - Pc["kappa"] / Pc["lam"])
    return Outcome(0.0, float(np.max(np.abs(c["p"] / pred - 1))))


@claim("camclay_critical_state", "Cam-clay",
       "drained MCC and OCC from OCR 1, 2, 8 end on eta = M and v = Gamma - lam ln(p/p_ref)",
       "critical state line", 1e-4, CAMCLAY_TEST + "test_drained_reaches_critical_state_line")
def _camclay_csl(r):
    return Outcome(0.0, r.camclay_paths[1])


@claim("camclay_undrained_oc_turns", "Cam-clay",
       "MCC and OCC undrained from OCR 1.5 (wet) and 6 (dry): share of the four paths that keep p until yield, "
       "then lose p (wet) or gain p (dry), and end at eta = M",
       "appendix: the undrained path turns left when loose, right when dense, on the yield curve", 0.0,
       CAMCLAY_TEST + "test_overconsolidated_undrained_paths_turn_left_wet_right_dry")
def _camclay_turns(r):
    # over-consolidated undrained paths turn left on the wet (loose) side of the yield
    # curve, right on the dry (dense) side, and end on the critical state line
    turns = camclay_undrained_turns(r.mcc, r.occ, r.Pc)
    return Outcome(1.0, float(np.mean([t["as_claimed"] for t in turns])), note="; ".join(
        f"{t['law']} OCR {t['OCR']:g}: p {t['p0']:.0f} -> {t['p_end']:.0f} kPa" for t in turns))


@claim("camclay_elastic_oedometric_slope", "Cam-clay", "Cam-clay inside the yield surface (OCR 4), oedometric dq/dp",
       "appendix: the elastic oedometric slope 3(1 - 2 nu)/(1 + nu)", 1e-10,
       CAMCLAY_TEST + "test_elastic_oedometric_slope", relative=True)
def _camclay_elastic(r):
    nu_e = float(r.Pc["nu_e"])
    return Outcome(3 * (1 - 2 * nu_e) / (1 + nu_e), camclay_elastic_oedometric_slope(r.mcc, r.Pc))


# --- Hvorslev-Roscoe: how trajectories arrive at one critical state ---------------------------
@claim("hvorslev_drained_arrival", "Hvorslev-Roscoe", "dense drained paths reach the critical state along one "
       "direction, p_cs dv/dp of the arrival (every dense e0) against the slow eigenvector of the flow linearised "
       "there", "trajectories arriving at a critical state", 1e-2,
       HVORSLEV_TEST + "test_dense_drained_paths_arrive_along_the_slow_eigenvector", relative=True)
def _arrival(r):
    hr = r.hvorslev[0]
    dense = [p for p in hr["paths"] if p["kind"] == "drained" and p["side"] == "dense"]
    closed = hr["drained_arrival_closed_form"]["slope_pcs_dv_dp"]
    worst = max((p["arrival"][2] / p["arrival"][0] for p in dense), key=lambda s: abs(s - closed))
    e0s = ", ".join(f"{p['e0']:.2f}" for p in dense)
    return Outcome(closed, worst, note=f"e0 = {e0s} at s3 = {hr['critical_state']['s3']:g} kPa")


@claim("hvorslev_one_plane", "Hvorslev-Roscoe", "drained, undrained and constant-p arrivals at one critical state "
       "lie in one plane: det of their unit directions in (p/p_cs, q/p_cs, v), integrated, against the closed forms",
       "Hvorslev's and Roscoe's surfaces: one tangent plane at the critical state", 2e-3,
       HVORSLEV_TEST + "test_arrivals_at_one_critical_state_are_not_coplanar", verdict="not_reproduced")
def _one_plane(r):
    hr = r.hvorslev[0]
    planes = {p["kind"]: p["plane_limit"] for p in hr["paths"] if p.get("plane_limit")}
    return Outcome(hr["arrival_triple_product_closed_form"], hr["arrival_triple_product"], note=(
        "NOT REPRODUCED: the arrivals are not coplanar (det = "
        f"{hr['arrival_triple_product']:.3f}; one tangent plane needs 0). The incremental plane's limit depends on "
        "the approach, normals " + ", ".join(f"{k} ({', '.join(f'{c:.3f}' for c in n)})" for k, n in planes.items())
        + "; at the critical state itself the zone is singular (E = 0, nu = 1/2) and allows dq = 0 only. The "
        "'uniquely defined' matrix of the paper's argument does not exist there."))


def _drained_loose(hr):
    return next(p for p in hr["paths"] if p["side"] == "loose" and p["kind"] == "drained")


@claim("hvorslev_loose_side", "Hvorslev-Roscoe", "loose drained paths end on the characteristic line, eta = M'' "
       "(and above the critical state line)", "loose paths arrive at the critical state from the other side", 1e-6,
       HVORSLEV_TEST + "test_loose_paths_stop_on_the_characteristic_line", verdict="not_reproduced")
def _loose_side(r):
    hr = r.hvorslev[0]
    loose = [p for p in hr["paths"] if p["side"] == "loose"]
    drained = _drained_loose(hr)
    no_res = drained_end(r.law, dict(r.P, k_res=0.0), s3=hr["critical_state"]["s3"], e0=drained["e0"], eps1=1.5)
    return Outcome(r.M2, drained["eta_end"], note=(
        "NOT REPRODUCED: loose paths stop on q = M'' p above the critical state line ("
        + ", ".join(f"{p['label']}: psi = {p['psi_end']:+.4f}" for p in loose) + "). Rowe's nu depends on the "
        "stress ratio only, so contraction ends at s1/s3 = 1 + M whatever the density, and the loose residual "
        "stiffness k_res (which lets loose undrained samples reach the line) carries a drained sample there "
        f"before psi = 0. With k_res = 0 the drained path tracks the knee below 1 + M and arrives (psi = "
        f"{no_res['psi']:+.1e} at eps1 = {no_res['eps1']:g}), at the price of the undrained stall below the line."))


@claim("hvorslev_loose_state_rowe", "Hvorslev-Roscoe", "with the state-dependent zero-dilatancy ratio (nu-law "
       "state_rowe, m_d = {m_d:g}) the same loose drained sample reaches the critical state: psi at eps1 = {eps1:g}",
       "loose paths arrive at the critical state", 2e-3,
       "tests/test_state_dilatancy.py::test_loose_drained_sample_reaches_the_critical_state", verdict="extension")
def _loose_state_rowe(r):
    hr = r.hvorslev[0]
    drained = _drained_loose(hr)
    law = EvesqueIsotropic(nu_law=StateRowe())
    end = drained_end(law, law.default_params(), s3=hr["critical_state"]["s3"], e0=drained["e0"])
    return Outcome(0.0, end["psi"], fields=dict(m_d=law.default_params()["m_d"], eps1=end["eps1"]), note=(
        f"granjax's option, not the paper's law: psi = {end['psi']:+.5f}, eta = {end['eta']:.4f} "
        f"(Rowe: psi = {drained['psi_end']:+.4f})"))


@claim("hvorslev_true_triaxial", "Hvorslev-Roscoe", "three independent increments: at one (p, q, v) the plane "
       "depends on the Lode parameter b; critical q/p at b = 0.5 from the law's characteristic ratio against Rowe's "
       "s1/s3 = 1 + M", "the notion is limited to axisymmetric problems", 1e-12,
       HVORSLEV_TEST + "test_true_triaxial_planes_depend_on_b")
def _true_triaxial(r):
    hr = r.hvorslev[0]
    tt, ts = hr["true_triaxial"], hr["true_triaxial_state"]
    return Outcome(eta_rowe(tt[-1]["b"], r.M), tt[-1]["eta_critical"], note=(
        f"REPRODUCED: at (p, q, v) = ({ts['p']:.4g}, {ts['q']:.4g}, {ts['v']:.4f}) the "
        "slope p_cs dv/dp of the plane is " + ", ".join(f"{t['slope_pcs_dv_dp']:.4f} (b = {t['b']:g})" for t in tt)
        + "; the critical ratio q/p is " + ", ".join(f"{t['eta_critical']:.3f}" for t in tt)
        + ": a fourth variable (b) decides the plane and the critical state."))
