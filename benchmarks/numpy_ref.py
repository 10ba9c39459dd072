"""A numpy implementation of the Evesque isotropic law (Rowe nu, density stiffness) on a
drained triaxial path under strain control, for scipy ``solve_ivp`` baselines.

Rows ``ds2 = ds3 = 0``, ``deps1 = rate``; the loading zone ``N(nu) dsig = E deps`` gives
``ds1 = E rate``, ``deps2 = deps3 = -nu rate``, ``dv = -v (1 - 2 nu) rate``.
"""

import numpy as np


def drained_rhs(params, s3, rate):
    M, E_ref, n, p_ref = params["M"], params["E_ref"], params["n"], params["p_ref"]
    Gamma, lam, k_p = params["Gamma"], params["lam"], params["k_p"]

    def f(t, y):
        s1, eps3, v = y
        p = (s1 + 2 * s3) / 3
        psi = v - (Gamma - lam * np.log(p / p_ref))
        rp = 1 + M * np.exp(-k_p * psi)
        r = s1 / s3
        E = E_ref * (s3 / p_ref) ** n * (rp - r) / (rp - 1)
        nu = s1 / (2 * (1 + M) * s3)
        return [E * rate, -nu * rate, -v * (1 - 2 * nu) * rate]

    return f


def drained_path(params, p0, e0, eps_end=0.2, rate=1e-3, method="RK45", rtol=1e-6, atol=1e-8, t_eval=None,
                 dense_output=False):
    from scipy.integrate import solve_ivp

    f = drained_rhs(params, p0, rate)
    return solve_ivp(f, (0.0, eps_end / rate), [p0, 0.0, 1 + e0], method=method, rtol=rtol, atol=atol,
                     t_eval=t_eval, dense_output=dense_output)


def _E(params, s1, s3, v):
    M, E_ref, n, p_ref = params["M"], params["E_ref"], params["n"], params["p_ref"]
    Gamma, lam, k_p = params["Gamma"], params["lam"], params["k_p"]
    p = (s1 + 2 * s3) / 3
    psi = v - (Gamma - lam * np.log(p / p_ref))
    rp = 1 + M * np.exp(-k_p * psi)
    return E_ref * (s3 / p_ref) ** n * (rp - s1 / s3) / (rp - 1)


def oedometric_path(params, p0, e0, s1_end=2000.0, rate=1.0, method="RK45", rtol=1e-6, atol=1e-8, t_eval=None,
                    dense_output=False):
    """``deps2 = deps3 = 0``, ``ds1 = rate`` (stress control) from an isotropic state:
    ``ds3 = nu/(1 - nu) ds1``, ``deps1 = (ds1 - 2 nu ds3)/E``, ``dv = -v deps1``."""
    from scipy.integrate import solve_ivp

    M = params["M"]

    def f(t, y):
        s1, s3, eps1, v = y
        nu = s1 / (2 * (1 + M) * s3)
        ds3 = nu / (1 - nu) * rate
        de1 = (rate - 2 * nu * ds3) / _E(params, s1, s3, v)
        return [rate, ds3, de1, -v * de1]

    return solve_ivp(f, (0.0, (s1_end - p0) / rate), [p0, p0, 0.0, 1 + e0], method=method, rtol=rtol, atol=atol,
                     t_eval=t_eval, dense_output=dense_output)


def undrained_path(params, p0, e0, eps_end=0.2, rate=1e-3, method="RK45", rtol=1e-6, atol=1e-8, dense_output=False):
    """``deps1 = rate``, ``depsv = 0``: constant ``p`` (``ds1 = -2 ds3 = E rate/(1 + nu)``)
    until ``nu = 1/2`` (``s1/s3 = 1 + M``, an event), then along the characteristic line
    ``ds1 = r* ds3``, ``ds3 = E rate/(r* - 1)`` (the paper's rule). Returns both phases'
    solutions."""
    from scipy.integrate import solve_ivp

    M = params["M"]
    v0 = 1 + e0

    def f1(t, y):
        s1, s3 = y
        nu = s1 / (2 * (1 + M) * s3)
        ds1 = _E(params, s1, s3, v0) * rate / (1 + nu)
        return [ds1, -0.5 * ds1]

    def hit(t, y):
        return y[0] / y[1] - (1 + M)

    hit.terminal, hit.direction = True, 1
    t_end = eps_end / rate
    a = solve_ivp(f1, (0.0, t_end), [p0, p0], method=method, rtol=rtol, atol=atol, events=hit,
                  dense_output=dense_output)
    r = 1 + M

    def f2(t, y):
        ds3 = _E(params, y[0], y[1], v0) * rate / (r - 1)
        return [r * ds3, ds3]

    b = solve_ivp(f2, (a.t[-1], t_end), a.y[:, -1], method=method, rtol=rtol, atol=atol, dense_output=dense_output)
    return a, b
