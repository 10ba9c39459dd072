"""Strain-induced anisotropy calibrated on the undrained KFS tests, after the drained fit.

    python examples/induced_anisotropy.py [-o induced-anisotropy]     (reads GRANJAX_KFS_DIR)

1. Fit the isotropic Evesque law (Rowe nu, density stiffness) to the 16 drained tests
   (``TMD``), as ``calibration/kfs.toml`` does.
2. Keep those parameters and fit (Levenberg-Marquardt, forward-mode derivatives) only
   the anisotropy ``delta_inf, xi0, k_delta`` of :class:`granjax.EvesqueInducedAnisotropy`
   (``nu' = nu + 2 delta (1 - 2 nu)``, ``nu'' = nu``, ``delta`` growing with deviatoric strain) to
   the undrained compression tests (``TMU``). The drained tests cannot see it: only
   ``C0`` and ``nu`` enter a drained test at constant ``s3``, so step 1 stays valid.
3. Write the report (``fit.json``, ``fit.png``...) of the undrained fit with the
   isotropic law's prediction beside it (``comparison`` in ``fit.json``, dashed in the
   plots), and ``improvement.json``: loss, R^2 and the smallest mean pressure per test,
   isotropic against induced.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import granjax as gj


# A start near the optimum: from (0.5, 0.003, 2) the first steps saturate delta_inf at its
# bound and Levenberg-Marquardt stalls at a loss of 0.110 (against 0.065 from here).
START = {"delta_inf": 0.65, "xi0": 0.001, "k_delta": 8.0}


def run(drained, undrained, n_points=30, out=None, free=("delta_inf", "xi0", "k_delta"), max_iter=40, log=print):
    t0 = time.perf_counter()
    iso = gj.EvesqueIsotropic()
    d = gj.fit(iso, drained, n_points=n_points, quantity_weights={"epsv": 0.3}, log=None, evaluate_tests=False)
    if log:
        log(f"drained fit ({len(drained)} tests): M = {d.params['M']:.4f}, loss {d.loss:.5g}")
    law = gj.EvesqueInducedAnisotropy()
    # Only the anisotropy is free: the drained parameters stay as fitted. The undrained
    # singular point stays at the characteristic state for delta_inf < 3/4 (transcritical),
    # so forward-mode derivatives through the switch are exact and Levenberg-Marquardt works.
    start = dict(d.params, **{k: START[k] for k in free})
    u = gj.fit(law, undrained, free=free, start=start, n_points=n_points, max_iter=max_iter,
               log=(lambda s: log("  " + s)) if log else None)
    base = gj.prediction(iso, d.params, undrained, n_points)
    s_iso = gj.scores(iso, d.params, undrained, n_points)
    s_ind = gj.scores(law, u.params, undrained, n_points)
    result = {
        "drained_params": d.params,
        "anisotropy": {k: u.params[k] for k in ("delta_inf", "xi0", "k_delta")},
        "standard_errors": u.se,
        "undrained_loss": {"isotropic": base.loss, "induced": u.loss, "reduction": 1.0 - u.loss / base.loss},
        "R2": {t.id: {q: {"isotropic": s_iso[t.id][q]["R2"], "induced": s_ind[t.id][q]["R2"]} for q in ("q", "p")}
               for t in undrained},
        "p_min": {t.id: {"measured": float(np.min(t.data["p"])),
                         "isotropic": _p_min(iso, d.params, t), "induced": _p_min(law, u.params, t)}
                  for t in undrained},
        "seconds": time.perf_counter() - t0,
    }
    if out is not None:
        out = Path(out)
        gj.write_report(out, u, undrained, compare=base, log=log)
        (out / "improvement.json").write_text(json.dumps(result, indent=2))
    return result, u


def _p_min(law, params, test):
    """The smallest mean pressure of the simulated test (the phase transformation)."""
    tr = gj.simulate_test(law, params, test)
    c = tr.columns()
    return float(np.min(c["p"]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default="induced-anisotropy")
    args = ap.parse_args(argv)
    drained, undrained = gj.load_kfs("TMD", "TMU")
    undrained = [t for t in undrained if t.direction > 0]  # the compression tests (the anisotropy is of compression)
    result, _ = run(drained, undrained, out=args.output)
    print(json.dumps({k: result[k] for k in ("anisotropy", "undrained_loss", "R2", "p_min")}, indent=1))


if __name__ == "__main__":
    main()
