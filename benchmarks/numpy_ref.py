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


def drained_path(params, p0, e0, eps_end=0.2, rate=1e-3, method="RK45", rtol=1e-6, atol=1e-8, t_eval=None):
    from scipy.integrate import solve_ivp

    f = drained_rhs(params, p0, rate)
    return solve_ivp(f, (0.0, eps_end / rate), [p0, 0.0, 1 + e0], method=method, rtol=rtol, atol=atol,
                     t_eval=t_eval)
