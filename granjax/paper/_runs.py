"""What the paper's claims compute: the closed forms and small checks each claim needs,
and :class:`Runs`, the simulations several claims (and the figures) share, each run once
on first use."""

from __future__ import annotations

from functools import cached_property

import jax.numpy as jnp
import numpy as np

from .._conventions import M_triaxial, rowe_M_from_phi
from ..driver import Options, check, initial_state, response, simulate
from .. import driver as st
from ..laws import CamClay, EvesqueAnisotropic, EvesqueIsotropic, oedometric_K0_rowe
from ._hvorslev import hvorslev_roscoe


def dilatancy(law, params, stage, sigma, v):
    """``depsv/deps1`` of the law's response to ``stage`` at ``sigma``."""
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


def nu_of_ratio(law, params):
    """``K -> nu`` at the stress ``(1, K, K)``: the ν-law as a function of ``s3/s1``."""
    return lambda K: float(law.nu_law.nu(params, jnp.array([1.0, K, K])))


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


def eta_rowe(b, M):
    """Critical ``q/p`` at Lode parameter ``b`` where ``s1/s3 = 1 + M``: ``3 M sqrt(1 - b + b^2)/(3 + M (1 + b))``."""
    return 3.0 * M * np.sqrt(1.0 - b + b * b) / (3.0 + M * (1.0 + b))


#: The friction angles of the oedometric K0 runs.
K0_PHIS = (25.0, 30.0, 35.0, 40.0)


class Runs:
    """The paper's law (Rowe's ``M = 2``, phi = 30°) and Cam-clay at ``M = 1.2`` (the
    same critical state: ``M'' = 3M/(3+M) = 1.2``), and the simulations that several
    claims and figures share, each run once, on first use."""

    def __init__(self):
        self.law = EvesqueIsotropic()
        self.P = self.law.default_params()
        self.M = self.P["M"]
        self.M2 = float(M_triaxial(self.M))
        self.drained = st.drained_triaxial(1e-3, "eps1 >= 0.25")
        self.oedometer = st.program(st.oedometric(1.0, "sig1 >= 10000"))
        self.mcc, self.occ = CamClay(variant="modified"), CamClay(variant="original")
        self.Pc = self.mcc.default_params()  # M = 1.2 = M'' of the Evesque law above

    @cached_property
    def undrained(self):
        """Fig. 2: dense undrained samples (e0 0.70, 0.75) on both branches; ``(curves,
        bifurcation summary per e0)``."""
        bif, curves = {}, {}
        for e0 in (0.70, 0.75):
            for branch in ("characteristic", "through"):
                prog = st.program(st.undrained(1e-3, "eps1 >= 0.05", branch=branch))
                c = check(simulate(self.law, self.P, prog, initial_state(p=100.0, e=e0)), prog).columns()
                curves[(e0, branch)] = c
                if branch == "characteristic":
                    pre = c["branch"] == 0
                    bif[e0] = dict(dp=float(np.max(np.abs(c["p"][pre] - 100.0))), eta=float(c["eta"][pre][-1]),
                                   p_end=float(c["p"][-1]), on_line=float(np.max(np.abs(c["eta"][~pre] - self.M2))))
        return curves, bif

    @cached_property
    def K0s(self):
        """Simulated oedometric ``s3/s1`` at each friction angle of :data:`K0_PHIS`."""
        out = {}
        for phi in K0_PHIS:
            Pm = dict(self.P, M=float(rowe_M_from_phi(phi)))
            tr = check(simulate(self.law, Pm, self.oedometer, initial_state(p=100.0, e=0.8)), self.oedometer)
            out[phi] = float(tr.final("sig3") / tr.final("sig1"))
        return out

    @cached_property
    def camclay_oedometric_eta(self):
        """Oedometric ``q/p`` of MCC (M = 1.2) and OCC (M = 1.8) at ``kappa/lam = 1e-3``."""
        out = {}
        for variant, law_c, Mc in (("modified", self.mcc, 1.2), ("original", self.occ, 1.8)):
            Pk = dict(self.Pc, M=Mc, kappa=1e-3 * self.Pc["lam"])
            prog = st.program(st.oedometric(10.0, "sig1 >= 1e5"))
            tr = check(simulate(law_c, Pk, prog, law_c.initial_state(Pk, p=100.0), Options(max_steps=20_000)))
            out[variant] = float(tr.final("eta"))
        return out

    @cached_property
    def camclay_paths(self):
        """Fig. 4: drained (OCR 1, 2, 8), undrained (p0 100, 300) and oedometric Cam-clay
        paths; ``(paths by kind, the drained ends' worst distance from the critical state)``."""
        mcc, Pc = self.mcc, self.Pc
        csl_err, fig4 = 0.0, {"drained": [], "undrained": [], "oedometric": []}
        for variant, law_c in (("MCC", mcc), ("OCC", self.occ)):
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
        return fig4, csl_err

    @cached_property
    def hvorslev(self):
        """The Hvorslev-Roscoe analysis (:func:`~granjax.paper.hvorslev_roscoe`): ``(summary, curves)``."""
        return hvorslev_roscoe(self.law, self.P)

    def comparison(self):
        """The appendix's incremental model against Cam-clay, path by path, as numbers."""
        s0 = jnp.array([100.0, 100.0, 100.0])
        out = []
        for name, law_x, Px in (("evesque (M = 2, e0 = 0.80)", self.law, self.P),
                                ("modified Cam-clay (M = 1.2, NC)", self.mcc, self.Pc),
                                ("original Cam-clay (M = 1.2, NC)", self.occ, self.Pc)):
            st0 = initial_state(p=100.0, v=1.8) if law_x is self.law else law_x.initial_state(self.Pc, p=100.0)
            dsig, deps, _, _ = response(law_x, Px, self.drained, s0, st0.v, st0.x)
            und = st.program(st.undrained(1e-3, "eps1 >= 0.05", branch="characteristic"))
            cu = check(simulate(law_x, Px, und, st0)).columns()
            co = simulate(law_x, Px, self.oedometer, st0)
            bifurcates = bool(np.any(cu["branch"] == 1))
            out.append(dict(
                model=name,
                drained_initial_dq_deps1_kPa=float((dsig[0] - dsig[2]) / deps[0]),
                drained_initial_dilatancy=float(deps.sum() / deps[0]),
                undrained_bifurcation=bifurcates,
                undrained_eta_at_bifurcation=float(cu["eta"][cu["branch"] == 0][-1]) if bifurcates else None,
                undrained_p_end_over_p0=float(cu["p"][-1] / 100.0),
                # OCC at M = 1.2 < 3/2 has no oedometric ray (its path sits at the vertex q = 0)
                oedometric_K0=float(co.final("sig3") / co.final("sig1")) if bool(co.ok()) else None,
            ))
        return out

    def figure_data(self):
        """The curves the figures draw (:mod:`._figures`), from the runs above."""
        grid = np.linspace(20, 45, 101)
        hr, curves = self.hvorslev
        return {
            "fig2_undrained.png": {"curves": self.undrained[0], "M2": self.M2},
            "k0_jaky.png": {"phi": grid, "rowe": np.array([float(oedometric_K0_rowe(rowe_M_from_phi(f))) for f in grid]),
                            "simulated": dict(self.K0s)},
            "fig4_camclay.png": self.camclay_paths[0],
            "hvorslev_roscoe.png": {"hr": hr, "curves": curves, "params": self.P},
        }
