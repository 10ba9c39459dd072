"""Strain-induced anisotropy calibrated on the undrained KFS tests, after the drained fit.

    python examples/induced_anisotropy.py [-o induced-anisotropy]     (reads GRANJAX_KFS_DIR)

1. Fit the isotropic Evesque law (Rowe nu, density stiffness) to the 16 drained tests
   (``TMD``), as ``calibration/kfs.toml`` does.
2. Keep those parameters and fit (grid scan + Nelder-Mead) only the anisotropy evolution ``delta_inf, xi0`` of
   :class:`granjax.EvesqueInducedAnisotropy` (``nu' = nu'' = nu + delta(xi)``) to the
   undrained compression tests (``TMU``). The drained tests cannot see it: only ``C0``
   and ``nu`` enter a drained test at constant ``s3``, so step 1 stays valid.
3. Write the report (``fit.json``, ``fit.png``...) of the undrained fit with the
   isotropic law's prediction beside it (``comparison`` in ``fit.json``, dashed in the
   plots), and ``improvement.json``: loss and R^2 per test, isotropic against induced.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import granjax as gj
from granjax._calibrate import FitResult


GRID_DELTA = (-0.1, -0.05, -0.02, 0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.4)
GRID_XI0 = (0.001, 0.003, 0.01, 0.03, 0.1, 0.3)


def _fixed(law, params, tests, n_points):
    """The isotropic law's prediction as a FitResult with no free parameter (for the report)."""
    groups = gj.prepare_tests(tests, n_points)
    r = gj.residuals(law, params, groups)
    return FitResult(law=law, params={k: float(v) for k, v in params.items()}, free=(), theta=jnp.zeros(0),
                     loss=float(r @ r), se={}, correlation=np.zeros((0, 0)), starts=[], history=[], groups=groups,
                     seconds=0.0, n_residuals=int(r.size), method="none (prediction)")


def run(drained, undrained, n_points=30, out=None, log=print):
    t0 = time.perf_counter()
    iso = gj.EvesqueIsotropic()
    d = gj.fit(iso, drained, n_points=n_points, quantity_weights={"epsv": 0.3}, log=None)
    if log:
        log(f"drained fit ({len(drained)} tests): M = {d.params['M']:.4f}, loss {d.loss:.5g}")
    law = gj.EvesqueInducedAnisotropy()
    base_params = {k: jnp.asarray(v) for k, v in dict(law.default_params(), **d.params).items()}
    # The loss surface is far from quadratic (with a large delta at small xi0 the undrained
    # singular point, a fold for delta > 0, comes early and the stresses along the line
    # followed after it grow far past the data), and forward-mode derivatives through that
    # switch are ill-conditioned (a known issue, tests/test_research.py): scan a grid,
    # then refine derivative-free (Nelder-Mead) from its best point.
    from scipy.optimize import minimize

    groups = gj.prepare_tests(undrained, n_points)
    lossf = jax.jit(lambda a, b: jnp.sum(gj.residuals(law, dict(base_params, delta_inf=a, xi0=b), groups) ** 2))
    grid = [(a, b, float(lossf(a, b))) for a in GRID_DELTA for b in GRID_XI0]
    a0, b0, _ = min(grid, key=lambda r: r[2])
    nm = minimize(lambda z: float(lossf(z[0], np.exp(z[1]))), [a0, np.log(b0)], method="Nelder-Mead",
                  options={"maxfev": 120, "xatol": 1e-5, "fatol": 1e-9})
    fitted = dict(base_params, delta_inf=float(nm.x[0]), xi0=float(np.exp(nm.x[1])))
    u = _fixed(law, fitted, undrained, n_points)
    u.free, u.method = ("delta_inf", "xi0"), "grid + Nelder-Mead"
    u.se = {"delta_inf": float("nan"), "xi0": float("nan")}
    u.correlation = np.full((2, 2), np.nan)
    base = _fixed(iso, d.params, undrained, n_points)
    s_iso = gj.scores(iso, d.params, undrained, n_points)
    s_ind = gj.scores(law, u.params, undrained, n_points)
    result = {
        "drained_params": d.params,
        "delta_inf": u.params["delta_inf"],
        "xi0": u.params["xi0"],
        "undrained_loss": {"isotropic": base.loss, "induced": u.loss},
        "grid": [{"delta_inf": a, "xi0": b, "loss": v} for a, b, v in grid],
        "R2": {t.id: {q: {"isotropic": s_iso[t.id][q]["R2"], "induced": s_ind[t.id][q]["R2"]} for q in ("q", "p")}
               for t in undrained},
        "seconds": time.perf_counter() - t0,
    }
    if out is not None:
        out = Path(out)
        gj.write_report(out, u, undrained, compare=base, log=log)
        (out / "improvement.json").write_text(json.dumps(result, indent=2))
    return result, u


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="induced-anisotropy")
    args = ap.parse_args(argv)
    drained, undrained = gj.load_kfs("TMD", "TMU")
    result, _ = run(drained, undrained, out=args.output)
    print(json.dumps({k: result[k] for k in ("delta_inf", "xi0", "undrained_loss", "R2")}, indent=1))


if __name__ == "__main__":
    main()
