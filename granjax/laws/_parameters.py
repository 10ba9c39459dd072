"""Parameter tables: every law component declares its parameters once.

A :class:`Parameter` holds what granjax knows about one parameter: its default, the values
the law admits (checked on concrete inputs, with a message naming the parameter and the
value), the box a calibration searches, whether a fit frees it by default, a unit and a
meaning. Each component (nu-law, stiffness law, the unloading zone, an anisotropy,
Cam-clay) lists its own in :meth:`parameters`; a law's table is the union of its
components' tables (:func:`table`), and from it derive

- ``law.parameter_names()`` and ``law.default_params()``,
- ``law.check_param_values(params)`` (each parameter's domain, then the component's
  constraints between parameters, e.g. Cam-clay's ``kappa < lam``),
- the calibration's bounds (``granjax.calibration._space.fit_bounds``) and default free set
  (``law.default_free()``).

Two parameters mean the same thing only when name **and** meaning agree
(:func:`same_meaning`): Rowe's ``M`` (``s1/s3 = 1 + M`` at the characteristic state) is not
Cam-clay's ``M`` (the critical ``q/p``), so a side-by-side fit never copies one into the
other, while the critical state line's ``Gamma`` and ``lam`` travel between the Evesque
laws and Cam-clay.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

INF = math.inf


@dataclass(frozen=True)
class Parameter:
    """One parameter of a law component.

    ``domain = (lo, hi)`` with ``closed = (lo admitted, hi admitted)`` is what the law
    admits; ``bounds`` is the box a fit searches (``None``: a fit maps the parameter with
    ``exp``, positive and unbounded; a reference such as ``p_ref`` is not freed by
    default); ``free``: freed by ``fit`` when no free set is given; ``why``: appended to
    the message of a value outside the domain.
    """

    name: str
    default: float | None
    meaning: str
    unit: str = "-"
    domain: tuple = (-INF, INF)
    closed: tuple = (False, False)
    bounds: tuple | None = None
    free: bool = False
    why: str = ""

    def admissible(self) -> str:
        """The domain in words: ``> 0``, ``>= 0``, ``in (-1, 0.5)``, ``in [0, 1)``."""
        lo, hi = self.domain
        if math.isinf(lo) and math.isinf(hi):
            return "finite"
        if math.isinf(hi):
            return f"{'>=' if self.closed[0] else '>'} {lo:g}"
        if math.isinf(lo):
            return f"{'<=' if self.closed[1] else '<'} {hi:g}"
        return f"in {'[' if self.closed[0] else '('}{lo:g}, {hi:g}{']' if self.closed[1] else ')'}"

    def admits(self, value) -> bool:
        lo, hi = self.domain
        if isinstance(value, (int, float)):  # the common case, without NumPy's overhead
            v = float(value)
            return math.isfinite(v) and (v >= lo if self.closed[0] else v > lo) and (
                v <= hi if self.closed[1] else v < hi)
        v = np.asarray(value, dtype=float)
        above = v >= lo if self.closed[0] else v > lo
        below = v <= hi if self.closed[1] else v < hi
        return bool(np.all(np.isfinite(v) & above & below))

    def check(self, law_name: str, value) -> None:
        if not self.admits(value):
            why = f" ({self.why})" if self.why else ""
            raise ValueError(f"law {law_name!r}: parameter {self.name} = {value} must be {self.admissible()}{why}")


def same_meaning(a: Parameter | None, b: Parameter | None) -> bool:
    """Whether two parameters are the same quantity (name and meaning agree)."""
    return a is not None and b is not None and a.name == b.name and a.meaning == b.meaning


def table(owner: str, parameters) -> dict[str, Parameter]:
    """The union of components' parameters, in order; a name declared twice must be the
    same parameter (``TypeError`` names both)."""
    out: dict[str, Parameter] = {}
    for p in parameters:
        if p.name in out and out[p.name] != p:
            raise TypeError(f"law {owner!r}: parameter {p.name!r} is declared twice, differently: "
                            f"{out[p.name]} and {p}")
        out.setdefault(p.name, p)
    return out


def check_values(owner: str, params: dict, parameters: dict[str, Parameter]) -> None:
    """Each given parameter inside its domain (missing ones are the structural check's)."""
    for name, p in parameters.items():
        if name in params:
            p.check(owner, params[name])


def user_parameters(names) -> tuple[Parameter, ...]:
    """Parameters of a user component that names them: a shipped parameter of that name
    where there is one (its default and domain), else one without default or check."""
    return tuple(CATALOGUE.get(n) or Parameter(n, None, "user parameter") for n in names)


def describe(parameters: dict[str, Parameter]) -> list[dict]:
    """The table as records (for documentation and ``fit.json``)."""
    return [dict(name=p.name, default=p.default, unit=p.unit, admissible=p.admissible(),
                 bounds=list(p.bounds) if p.bounds else None, free=p.free, meaning=p.meaning)
            for p in parameters.values()]


POSITIVE = dict(domain=(0.0, INF))
NON_NEGATIVE = dict(domain=(0.0, INF), closed=(True, False))

# --- the nu-laws ------------------------------------------------------------------------
ROWE_M = Parameter("M", 2.0, "Rowe's characteristic ratio: nu = 1/2 where s1/s3 = 1 + M", **POSITIVE,
                   bounds=(0.3, 6.0), free=True)
BETA_LO = Parameter("beta_lo", 1.0, "exponent of nu beyond the characteristic state (1: Rowe)", **POSITIVE,
                    bounds=(0.2, 5.0), free=True)
BETA_HI = Parameter("beta_hi", 1.0, "exponent of nu between the isotropic and the characteristic state "
                    "(above x_break for broken_rowe; 1: Rowe)", **POSITIVE, bounds=(0.2, 5.0), free=True)
X_BREAK = Parameter("x_break", 0.6, "s3/s1 above which broken_rowe leaves Rowe (0.6 for Hostun sand)",
                    domain=(0.0, 1.0), bounds=(0.2, 0.95))
M_D = Parameter("m_d", 3.5, "state dependence of the zero-dilatancy ratio: r_d = 1 + M exp(m_d psi)",
                **NON_NEGATIVE, bounds=(0.0, 20.0), free=True)

# --- stiffness laws -----------------------------------------------------------------------
E_REF = Parameter("E_ref", 60_000.0, "loading stiffness E = 1/C0 at s3 = p_ref", "kPa", **POSITIVE,
                  bounds=(1e3, 1e6), free=True)
N_EXP = Parameter("n", 0.5, "pressure exponent of E: E ~ (s3/p_ref)^n", **NON_NEGATIVE, bounds=(0.0, 1.0), free=True)
P_REF = Parameter("p_ref", 100.0, "reference pressure", "kPa", **POSITIVE)
CSL_GAMMA = Parameter("Gamma", 1.90, "critical state line: v = Gamma - lam ln(p/p_ref)", domain=(1.0, INF),
                      bounds=(1.2, 3.0), free=True, why="a specific volume")
CSL_LAM = Parameter("lam", 0.03, "slope of the critical state line in v - ln p", **NON_NEGATIVE,
                    bounds=(1e-3, 0.3), free=True)
K_P = Parameter("k_p", 4.0, "density dependence of the peak ratio: r_p = 1 + M exp(-k_p psi)", **NON_NEGATIVE,
                bounds=(0.0, 20.0), free=True)
K_RES = Parameter("k_res", 0.05, "loose residual stiffness past the knee, a fraction of the characteristic "
                  "state's form", domain=(0.0, 1.0), closed=(True, False), bounds=(0.0, 0.9))

A_E = Parameter("a_E", 2.0, "exponent of the stiffness's decay to the peak: E ~ y |y|^(a_E - 1), "
                "y = (r_p - r)/(r_p - 1) (1: the density law; 2: Duncan-Chang's hyperbola)",
                domain=(1.0, INF), closed=(True, False), bounds=(1.0, 4.0), free=True,
                why="below 1 the tangent stiffness has an infinite slope at the peak")
K_E = Parameter("k_E", 0.0, "void ratio dependence of the stiffness: E ~ exp(-k_E (v - Gamma))",
                bounds=(-10.0, 30.0), free=True)

# --- the Evesque laws' own ------------------------------------------------------------------
K_U = Parameter("k_u", 3.0, "unloading stiffness over the loading scale E_ref (s/p_ref)^n", **POSITIVE,
                bounds=(1.0, 20.0))
NU_U = Parameter("nu_u", 0.2, "Poisson ratio of the unloading zone", domain=(-1.0, 0.5), bounds=(0.0, 0.45))
ALPHA = Parameter("alpha", 1.0, "Eq. 1: lateral diagonal of N", bounds=(0.5, 2.0), free=True)
NU_PRIME = Parameter("nu_prime", 0.25, "Eq. 1: axial strain from lateral stress, N's first row (1, -nu', -nu')",
                     bounds=(0.0, 0.5), free=True)
NU_DPRIME = Parameter("nu_dprime", 0.25, "Eq. 1: lateral strain from the other lateral stress", bounds=(0.0, 0.5),
                      free=True)
DELTA_INF = Parameter("delta_inf", 0.5, "asymptotic strain-induced anisotropy delta", domain=(-1.0, 0.75),
                      bounds=(-0.5, 0.75), free=True,
                      why="at 3/4 and above the undrained singular point becomes a fold before the characteristic state")
XI0 = Parameter("xi0", 0.005, "deviatoric strain over which the anisotropy grows", **POSITIVE, bounds=(1e-5, 1.0),
                free=True)
K_DELTA = Parameter("k_delta", 0.0, "loss of induced anisotropy with density: exp(k_delta min(psi, 0))",
                    **NON_NEGATIVE, bounds=(0.0, 50.0), free=True)

# --- the compression zone of evesque_compression --------------------------------------------------
LAM_C = Parameter("lam_c", 0.02, "compressibility of the skeleton at p_ref: deps_v = e/(1+e) lam_c (p/p_ref)^n_c "
                  "dp/p in loading (Bauer's law, lam_c = n_c (3 p_ref/h_s)^n_c)", **POSITIVE, bounds=(1e-4, 0.3),
                  free=True)
N_C = Parameter("n_c", 0.3, "pressure exponent of the skeleton's compressibility (Bauer's n)", domain=(0.0, 1.0),
                closed=(True, False), bounds=(0.0, 0.95), free=True)
K_C = Parameter("k_c", 0.0, "density dependence of the skeleton's compressibility: 1/K ~ exp(k_c (v - Gamma)) "
                "(looser: more compressible)", bounds=(-10.0, 30.0), free=True)
NU_C_MAX = Parameter("nu_c_max", 0.45, "largest Poisson ratio of the compression zone: nu_c = min(nu, nu_c_max)",
                     domain=(0.0, 0.5), bounds=(0.3, 0.49),
                     why="the compression zone must contract (nu_c < 1/2) and keep Eq. 9's K0 (nu_c = nu there)")

# --- Cam-clay ----------------------------------------------------------------------------------
CAMCLAY_M = Parameter("M", 1.2, "Cam-clay's critical stress ratio q/p", **POSITIVE, bounds=(0.3, 6.0), free=True)
CAMCLAY_LAM = replace(CSL_LAM, default=0.1, domain=(0.0, INF), closed=(False, False))
KAPPA = Parameter("kappa", 0.02, "slope of the swelling line in v - ln p", **POSITIVE, bounds=(1e-4, 0.1), free=True)
NU_E = Parameter("nu_e", 0.25, "elastic Poisson ratio", domain=(-1.0, 0.5), bounds=(0.0, 0.45))
CAMCLAY_GAMMA = replace(CSL_GAMMA, default=2.0)

#: The shipped parameters by name, for user components that name theirs (Rowe's M for "M").
CATALOGUE = {p.name: p for p in (ROWE_M, BETA_LO, BETA_HI, X_BREAK, M_D, E_REF, N_EXP, P_REF, CSL_GAMMA, CSL_LAM, K_P,
                                 K_RES, A_E, K_E, K_U, NU_U, ALPHA, NU_PRIME, NU_DPRIME, DELTA_INF, XI0, K_DELTA, LAM_C, N_C, K_C, NU_C_MAX,
                                 KAPPA, NU_E)}
