"""The fitted law's critical state and friction angles, read from its parameters by
their meaning (:func:`critical_state`, :func:`critical_void_ratio`), and the peak angles
of the data and of the model's curves (:func:`friction`: ``fit.json``'s ``friction``)."""

from __future__ import annotations

import numpy as np

from ._evaluate import evaluation_of


def critical_state(law, params) -> dict:
    """The law's critical (characteristic) state in triaxial terms, from its parameters by
    their meaning: ``phi_cs`` (degrees), ``M_compression`` and ``M_extension`` (``|q|/p``
    there). Rowe's ``M``: ``s1/s3 = 1 + M`` (``s3/s1`` in extension); Cam-clay's ``M``: the
    critical ``q/p`` itself (the same in extension); hypoplasticity's ``phi_c``
    (Matsuoka-Nakai: the same angle in compression and extension). Empty for a law with
    none of them."""
    from .._conventions import M_triaxial, phi_from_rowe_M, rowe_M_from_phi
    from ..laws import PHI_C
    from ..laws import CAMCLAY_M, ROWE_M, same_meaning

    table = law.parameter_table()
    if same_meaning(table.get("M"), CAMCLAY_M):
        M = float(params["M"])
        return {"phi_cs": float(np.degrees(np.arcsin(3.0 * M / (6.0 + M)))), "M_compression": M, "M_extension": M}
    if same_meaning(table.get("M"), ROWE_M):
        rowe = float(params["M"])
    elif same_meaning(table.get("phi_c"), PHI_C):
        rowe = float(rowe_M_from_phi(float(params["phi_c"])))
    else:
        return {}
    # extension mirrors compression: s3/s1 = 1 + M, so |q|/p = 3M/(3 + 2M)
    return {"phi_cs": float(phi_from_rowe_M(rowe)), "M_compression": float(M_triaxial(rowe)),
            "M_extension": 3.0 * rowe / (3.0 + 2.0 * rowe)}


def critical_void_ratio(law, params, p):
    """The law's critical state line ``e_cs(p)``, by its parameters' meaning: the Evesque
    laws' and Cam-clay's ``v = Gamma - lam ln(p/p_ref)``, hypoplasticity's
    ``e_c = e_c0 exp(-(3p/h_s)^n)``; ``None`` for a law with neither."""
    from ..laws import EC0, HS, N_B, limit_void_ratios
    from ..laws import CSL_GAMMA, same_meaning
    from ..laws import critical_specific_volume

    table = law.parameter_table()
    if same_meaning(table.get("Gamma"), CSL_GAMMA):  # (Cam-clay's Gamma has the same meaning)
        return np.asarray(critical_specific_volume(params, p)) - 1.0
    if all(same_meaning(table.get(r.name), r) for r in (EC0, HS, N_B)):
        return np.asarray(limit_void_ratios({k: float(v) for k, v in params.items()}, p)[1])
    return None


def peak_angle(cols):
    from .._conventions import phi_from_rowe_M
    from ._labtest import principal_stresses

    s1, s3 = principal_stresses(cols)
    r = float(np.max(np.maximum(s1, s3) / np.maximum(np.minimum(s1, s3), 1e-9)))
    return float(phi_from_rowe_M(r - 1.0))


def friction(res) -> dict:
    """``fit.json``'s ``friction``: the fitted law's critical state
    (:func:`critical_state`) and, per shear test, the peak friction angle
    ``asin((r - 1)/(r + 1))`` at the largest principal stress ratio ``r`` of the data and
    of the model's curve."""
    ev = evaluation_of(res)
    out = critical_state(res.law, res.params)
    shear = [t for t in list(ev.fitted) + list(ev.predicted) if t.kind != "oedometric"]
    if shear:
        ps = np.concatenate([np.asarray(t.data["p"], dtype=float) for t in shear])
        ps = ps[ps > 0]
        grid = np.geomspace(max(float(ps.min()) / 2, 1.0), float(ps.max()) * 2, 40)
        e_cs = critical_void_ratio(res.law, res.params, grid)
        if e_cs is not None:
            out["csl"] = {"p": grid.tolist(), "e": e_cs.tolist()}
    peak = {t.id: {"data": peak_angle(t.data), "model": peak_angle(ev.curves[t.id])}
            for t in list(ev.fitted) + list(ev.predicted) if t.kind != "oedometric" and t.id in ev.curves}
    if peak:
        out["peak_phi"] = peak
    return out
