"""Start values from the data: what the measured tests say about a law's parameters
before any fit, so that a new material is not fitted from another sand's numbers.

Each estimator reads one property of the fitted tests and gives the parameter of that
meaning (name **and** meaning, :func:`~granjax.laws._parameters.same_meaning`), in any law
that has it:

- Rowe's ``M`` (``s1/s3 = 1 + M`` at the characteristic state) and the hypoplastic
  ``phi_c``: the median stress ratio at the end of the shear tests (drained and undrained,
  compression and extension mirrored), where a triaxial test approaches its critical state;
- the critical state line ``Gamma``, ``lam``: a straight line through the tests' end
  states in ``v - ln p``;
- ``k_p`` (the peak's density dependence) and ``m_d`` (the zero-dilatancy ratio's): the
  peak ratio and the ratio where the volume turns from contraction to dilation, against
  the state parameter there;
- the stiffness ``E_ref``, ``n`` (and ``k_E``): the initial slopes of the drained tests'
  ``q - eps1`` curves against their cell pressures (and void ratios);
- the compression zone ``lam_c``, ``n_c`` (and ``k_c``), and hypoplasticity's Bauer
  ``hs``, ``n``: the slope ``-d ln e / d ln p`` of the oedometers' first loading.

A parameter without the data for it keeps its default; every estimate is clipped into
the fit's box and says where it came from (the report shows it). Cam-clay keeps its own
start rule (:meth:`granjax.CamClay.start_for`: data starts were measured to
stall it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._conventions import phi_from_rowe_M
from ..laws import (
    CSL_GAMMA,
    CSL_LAM,
    E_REF,
    HS,
    K_C,
    K_E,
    K_P,
    LAM_C,
    M_D,
    N_B,
    N_C,
    N_EXP,
    PHI_C,
    ROWE_M,
    critical_specific_volume,
    same_meaning,
)
from ._kinds import OEDOMETER_SEATING_STRESS
from ._labtest import LabTest, principal_stresses, specific_volume


@dataclass(frozen=True)
class Estimate:
    """A start value and how the data gave it."""

    value: float
    source: str


# --- what the tests show ----------------------------------------------------------------
def _ratio(s1, s3):
    """The principal stress ratio major over minor (compression and extension alike)."""
    return np.maximum(s1, s3) / np.maximum(np.minimum(s1, s3), 1e-9)


@dataclass(frozen=True)
class Shear:
    """One shear test's landmarks."""

    kind: str
    p0: float
    v0: float
    r_end: float
    p_end: float
    v_end: float
    r_peak: float
    v_peak: float
    p_peak: float
    rowe: float | None      # median s1/s3 over 1 - depsv/deps1 in a drained test's plastic flow (Rowe's 1 + M)
    turn: tuple | None      # (r, v, p) where a drained test turns from contraction to dilation
    tangent: float | None   # initial slope of q - eps1 (drained compression)
    critical: bool          # whether it ends at constant volume (drained) or on its stress path's line (undrained)


#: |depsv/deps1| at the end of a drained test below which it has reached its critical
#: state (constant volume): only such tests' end ratios give the critical stress ratio
CRITICAL_RATE = 0.05


def shear_landmarks(t: LabTest) -> Shear:
    s1, s3 = principal_stresses(t.data)
    p, q = (np.asarray(t.data[k], dtype=float) for k in ("p", "q"))
    v, r = specific_volume(t), _ratio(s1, s3)
    tail = slice(max(0, t.n - max(3, t.n // 20)), t.n)  # the last 5 % of the rows
    k = int(np.argmax(r))
    turn = tangent = None
    critical, rowe = True, None
    if t.kind == "drained":
        e1, ev = (np.asarray(t.data[n], dtype=float)[tail] for n in ("eps1", "epsv"))
        rate = np.polyfit(e1, ev, 1)[0] if np.ptp(e1) > 0 else np.inf
        critical = abs(rate) < CRITICAL_RATE
        rowe = _rowe_ratio(t, r, q) if t.direction > 0 else None  # (its form is compression's)
        ev = np.asarray(t.data["epsv"], dtype=float)
        j = int(np.argmax(ev))
        if 0 < j < t.n - 1 and ev[j] - ev[-1] > 0.1 * max(abs(ev[j]), 1e-6):
            turn = (float(r[j]), float(v[j]), float(p[j]))
        if t.direction > 0:
            tangent = _initial_slope(np.asarray(t.data["eps1"], dtype=float), q)
    return Shear(kind=t.kind, p0=float(t.p0), v0=float(1.0 + t.e0), r_end=float(np.median(r[tail])),
                 p_end=float(np.median(p[tail])), v_end=float(np.median(v[tail])), r_peak=float(r[k]),
                 v_peak=float(v[k]), p_peak=float(p[k]), rowe=rowe, turn=turn, tangent=tangent, critical=critical)


def _rowe_ratio(t: LabTest, r, q):
    """Rowe's ``1 + M = R / (1 - depsv/deps1)`` (``R = s1/s3``), the median over the part
    of a drained test past 70 % of its largest ``q`` (plastic flow: elastic strains are
    small there), by differences over twenty steps of the record."""
    e1, ev = (np.asarray(t.data[n], dtype=float) for n in ("eps1", "epsv"))
    flow = np.flatnonzero(np.abs(q - q[0]) >= 0.7 * np.max(np.abs(q - q[0])))
    if flow.size < 3:
        return None
    idx = np.unique(np.linspace(flow[0], t.n - 1, 21).astype(int))
    de1, dev = np.diff(e1[idx]), np.diff(ev[idx])
    ok = np.abs(de1) > 0
    D = 1.0 - dev[ok] / de1[ok]
    R = 0.5 * (r[idx][1:] + r[idx][:-1])[ok]
    good = D > 0.05
    return float(np.median(R[good] / D[good])) if np.any(good) else None


def _initial_slope(eps1, q):
    """``dq/deps1`` at the start: a line through the first point and those up to a tenth
    of the largest ``q`` (at least three points)."""
    dq = q - q[0]
    top = float(np.max(dq))
    if not top > 0:
        return None
    n = max(3, int(np.searchsorted(np.maximum.accumulate(dq), 0.1 * top)) + 1)
    x, y = eps1[:n] - eps1[0], dq[:n]
    if not np.any(x > 0):
        return None
    slope = float(np.sum(x * y) / np.sum(x * x))
    return slope if slope > 0 else None


def compression_slopes(t: LabTest, n_grid=8):
    """``(sig1, e, -d ln e / d ln sig1)`` between log-spaced points of an oedometer's first
    loading above the seating stress."""
    s = np.asarray(t.data["sig1"], dtype=float)
    e = specific_volume(t) - 1.0
    top = int(np.argmax(s))
    s, e = s[t.first: top + 1], e[t.first: top + 1]
    keep = s >= OEDOMETER_SEATING_STRESS
    s, e = s[keep], e[keep]
    if s.size < 4 or s.max() < 2 * s.min():
        return np.zeros((0, 3))
    grid = np.geomspace(s.min(), s.max(), n_grid)
    order = np.argsort(s)
    eg = np.interp(grid, s[order], e[order])
    slope = -np.diff(np.log(eg)) / np.diff(np.log(grid))
    mid = np.sqrt(grid[1:] * grid[:-1])
    e_mid = 0.5 * (eg[1:] + eg[:-1])
    ok = slope > 0
    return np.stack([mid[ok], e_mid[ok], slope[ok]], axis=1)


# --- the estimators ---------------------------------------------------------------------
def _lstsq(columns, y):
    A = np.stack([np.ones_like(y)] + list(columns), axis=1)
    return np.linalg.lstsq(A, y, rcond=None)[0]


def _spread(x, rel):
    return x.size >= 2 and float(np.ptp(x)) > rel


def estimate_parameters(tests, p_ref=100.0) -> dict[str, tuple[str, Estimate]]:
    """Every estimate the tests allow, by the parameter record's meaning: ``{meaning:
    (name, Estimate)}``. Shear tests give the stress ratios, the critical state line, the
    peak and turning ratios and the stiffness; oedometers give the compressibility."""
    shear = [shear_landmarks(t) for t in tests if t.kind in ("drained", "undrained")]
    oedo = [t for t in tests if t.kind == "oedometric"]
    out = {}

    def put(record, value, source):
        out[record.meaning] = (record.name, Estimate(float(value), source))

    M = None
    at_critical = [s for s in shear if s.critical]
    rowe = [s.rowe for s in shear if s.rowe is not None]
    r = how = None
    if at_critical:
        r = float(np.median([s.r_end for s in at_critical]))
        how = (f"median end stress ratio s1/s3 = {r:.3g} of {len(at_critical)} shear test(s) at their critical state "
               "(drained at constant volume, or undrained)")
    elif rowe:
        r = float(np.median(rowe))
        how = (f"Rowe's stress-dilatancy s1/s3 / (1 - depsv/deps1) = {r:.3g}, median over the plastic flow of "
               f"{len(rowe)} drained test(s) (none ends at constant volume)")
    elif shear:
        r = float(np.median([s.r_end for s in shear]))
        how = f"median end stress ratio s1/s3 = {r:.3g} of {len(shear)} shear test(s)"
    if r is not None:
        M = r - 1.0
        put(ROWE_M, M, how + ", minus 1")
        put(PHI_C, float(phi_from_rowe_M(M)), f"sin phi = (r - 1)/(r + 1), r the {how}")
    # the critical state line through every shear test's end state: the few at constant
    # volume alone place it worse (two to four points; measured on the demo and KFS)
    lp = np.log(np.array([s.p_end for s in shear]) / p_ref) if shear else np.zeros(0)
    v_end = np.array([s.v_end for s in shear])
    lam = Gamma = None
    if _spread(lp, np.log(1.5)):
        b = _lstsq([lp], v_end)
        lam = float(np.clip(-b[1], 0.005, 0.2))
        put(CSL_LAM, lam, f"slope of the {len(shear)} shear tests' end states in v - ln p")
    if shear:
        lam_used = lam if lam is not None else CSL_LAM.default
        Gamma = float(np.mean(v_end + lam_used * lp))
        put(CSL_GAMMA, Gamma, f"the {len(shear)} shear tests' end states, v + lam ln(p/p_ref) averaged")
    if M is not None and Gamma is not None:
        line = {"Gamma": Gamma, "lam": lam if lam is not None else CSL_LAM.default, "p_ref": p_ref}

        def psi(v, p):  # Been & Jefferies' state parameter on the estimated line
            return v - float(critical_specific_volume(line, p))

        k_p = [-np.log((s.r_peak - 1.0) / M) / psi(s.v_peak, s.p_peak) for s in shear
               if psi(s.v_peak, s.p_peak) < -0.01 and s.r_peak - 1.0 > 1.02 * M]
        if k_p:
            put(K_P, np.median(k_p), f"peak ratio against the state parameter there, median of {len(k_p)} dense test(s)")
        m_d = [np.log((s.turn[0] - 1.0) / M) / psi(s.turn[1], s.turn[2]) for s in shear
               if s.turn is not None and psi(s.turn[1], s.turn[2]) < -0.01 and s.turn[0] - 1.0 < 0.98 * M]
        if m_d:
            put(M_D, np.median(m_d), f"ratio where the volume turns to dilation against the state parameter, "
                f"median of {len(m_d)} dense test(s)")
    stiff = [s for s in shear if s.tangent is not None]
    if stiff:
        lE = np.log([s.tangent for s in stiff])
        ls3 = np.log([s.p0 / p_ref for s in stiff])
        dv = np.array([s.v0 for s in stiff]) - (Gamma if Gamma is not None else CSL_GAMMA.default)
        if len(stiff) >= 4 and _spread(ls3, np.log(1.5)) and _spread(dv, 0.03):
            b = _lstsq([ls3, dv], lE)
            put(K_E, -b[2], f"initial slopes of {len(stiff)} drained tests against their void ratios")
        elif _spread(ls3, np.log(1.5)):
            b = _lstsq([ls3], lE)
        else:
            b = np.array([np.mean(lE) - N_EXP.default * np.mean(ls3), N_EXP.default])
        put(E_REF, np.exp(b[0]), f"initial slopes dq/deps1 of {len(stiff)} drained test(s), at s3 = p_ref")
        if _spread(ls3, np.log(1.5)):
            put(N_EXP, b[1], f"initial slopes of {len(stiff)} drained tests against their cell pressures")
    slopes = [(t, compression_slopes(t)) for t in oedo]
    slopes = [(t, s) for t, s in slopes if len(s)]
    if slopes:
        sin_phi = (M / (M + 2.0)) if M is not None else 0.5
        k0 = 1.0 - sin_phi  # Jaky: the oedometer's p = sig1 (1 + 2 K0)/3
        rows = np.concatenate([s for _, s in slopes])
        lpo = np.log(rows[:, 0] * (1.0 + 2.0 * k0) / 3.0 / p_ref)
        ls = np.log(rows[:, 2])
        dvo = 1.0 + rows[:, 1] - (Gamma if Gamma is not None else CSL_GAMMA.default)
        where = f"the first loading of {len(slopes)} oedometer(s) (-d ln e/d ln p, p from Jaky's K0 = {k0:.2f})"
        if len(slopes) >= 3 and _spread(dvo, 0.03):
            b = _lstsq([lpo, dvo], ls)
            put(K_C, b[2], where + ", against the void ratio")
        else:
            b = _lstsq([lpo], ls)
        n_c = float(np.clip(b[1], 0.02, 0.9))
        put(N_C, n_c, where)
        put(LAM_C, np.exp(b[0]), where + ", at p_ref")
        # Bauer (hypoplasticity): -d ln e/d ln p = n (3p/hs)^n
        lp3 = np.log(rows[:, 0] * (1.0 + 2.0 * k0))
        c = _lstsq([lp3], ls)
        n_b = float(np.clip(c[1], 0.05, 0.9))
        put(N_B, n_b, where.replace("-d ln e/d ln p", "Bauer's law"))
        put(HS, np.exp((np.log(n_b) - c[0]) / n_b), where.replace("-d ln e/d ln p", "Bauer's law"))
    return out


def data_start(law, tests, names, bounds=None) -> dict[str, Estimate]:
    """Data-derived start values of ``law``'s parameters ``names`` (those the data say
    something about; the others are left out), each clipped inside the fit's box
    (``bounds``: name -> (lo, hi), default the parameter table's)."""
    table = law.parameter_table()
    p_ref = float(law.default_params().get("p_ref", 100.0))
    found = estimate_parameters(tests, p_ref)
    out = {}
    for name in names:
        record = table.get(name)
        if record is None or record.meaning not in found or found[record.meaning][0] != name:
            continue
        if not same_meaning(record, _RECORDS[record.meaning]):
            continue
        est = found[record.meaning][1]
        box = (bounds or {}).get(name, record.bounds)
        value = est.value
        if box is not None:
            lo, hi = box
            margin = 1e-3 * (hi - lo)
            value = float(np.clip(value, lo + margin, hi - margin))
        if not np.isfinite(value) or not record.admits(value):
            continue
        out[name] = Estimate(value, est.source + ("" if value == est.value else f" (clipped from {est.value:.4g})"))
    return out


_RECORDS = {r.meaning: r for r in (ROWE_M, PHI_C, CSL_GAMMA, CSL_LAM, K_P, M_D, E_REF, N_EXP, K_E, LAM_C, N_C, K_C,
                                   HS, N_B)}
