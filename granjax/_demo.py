"""The embedded default job: the paper's tests simulated, with plots and key numbers.

Drained triaxial compression at constant s3 for loose, medium and dense samples; the
undrained test of a dense sample on both bifurcation branches; oedometric compression
with the Rowe law. Everything comes from the code; the printed numbers are compared
with the closed forms of SPEC §2.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import _stage as st
from ._conventions import M_triaxial
from ._driver import check, initial_state, response, simulate
from ._evesque import EvesqueIsotropic, oedometric_K0_rowe
from ._io import write_csv, write_json
from ._plot import plot_trajectories


def paper_tests(outdir="granjax-out", p0=100.0, densities=(0.95, 0.82, 0.70), log=print):
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    law = EvesqueIsotropic()
    params = law.default_params()
    M = params["M"]
    summary = {"law": "evesque (Rowe nu-law, density stiffness)", "params": params}

    drained = st.program(st.drained_triaxial(1e-3, "eps1 >= 0.25"))
    items = []
    for e0 in densities:
        traj = check(simulate(law, params, drained, initial_state(p=p0, e=e0)), drained)
        c = traj.columns()
        write_csv(traj, out / f"drained_e{e0:.2f}.csv")
        items.append((f"drained e0={e0:.2f}", c, None))
        s0 = initial_state(p=p0, e=e0)
        _, deps, _, _ = response(law, params, drained.stages[0], s0.sigma, s0.v)
        summary[f"drained_e{e0:.2f}"] = {
            "q_peak_kPa": float(c["q"].max()), "eta_peak": float(c["eta"].max()),
            "eta_end": float(c["eta"][-1]), "epsv_end": float(c["epsv"][-1]),
            "depsv_deps1_origin": float(deps.sum() / deps[0]),
        }
    plot_trajectories(items, out / "drained.png", title="Drained triaxial compression (s3 = const)",
                      lines=[(M_triaxial(M), "q = M'' p")])
    log(f"drained: dεv/dε1 at the origin = {summary[f'drained_e{densities[0]:.2f}']['depsv_deps1_origin']:.4f} "
        f"(M/(1+M) = {M / (1 + M):.4f}); peak η = "
        + ", ".join(f"{summary[f'drained_e{e:.2f}']['eta_peak']:.3f} (e0={e:.2f})" for e in densities))

    items = []
    for branch, style in (("characteristic", None), ("through", {"ls": "--"})):
        prog = st.program(st.undrained(1e-3, "eps1 >= 0.05", branch=branch))
        traj = check(simulate(law, params, prog, initial_state(p=p0, e=densities[-1])), prog)
        c = traj.columns()
        write_csv(traj, out / f"undrained_{branch}.csv")
        items.append((f"undrained dense, branch={branch}", c, style))
        pre = c["branch"] == 0
        summary[f"undrained_{branch}"] = {
            "max_abs_dp_before_bifurcation": float(np.max(np.abs(c["p"][pre] - p0))),
            "eta_at_bifurcation": float(c["eta"][pre][-1]),
            "M_double_prime": float(M_triaxial(M)),
            "p_end": float(c["p"][-1]), "q_end": float(c["q"][-1]),
        }
    plot_trajectories(items, out / "undrained.png",
                      title="Undrained, dense: vertical, then along q = M s3 (dashed: 'through')",
                      lines=[(M_triaxial(M), "q = M'' p")])
    u = summary["undrained_characteristic"]
    log(f"undrained: |Δp| before the bifurcation ≤ {u['max_abs_dp_before_bifurcation']:.2e} kPa; "
        f"bifurcation at η = {u['eta_at_bifurcation']:.6f} (M'' = {u['M_double_prime']:.6f}); "
        f"p then rises to {u['p_end']:.1f} kPa")

    oedo = st.program(st.oedometric(1.0, f"sig1 >= {100 * p0}"))
    traj = check(simulate(law, params, oedo, initial_state(p=p0, e=densities[1])), oedo)
    c = traj.columns()
    write_csv(traj, out / "oedometric.csv")
    K0 = float(c["sig3"][-1] / c["sig1"][-1])
    summary["oedometric"] = {"K0_computed": K0, "K0_closed_form": float(oedometric_K0_rowe(M)),
                             "jaky_1_minus_sin_phi": float(1 - np.sin(np.arcsin(M / (M + 2))))}
    plot_trajectories([("oedometric", c, None)], out / "oedometric.png", title="Oedometric compression")
    log(f"oedometric: K0 = s3/s1 = {K0:.5f} at s1 = 100 s1,0 (closed form {summary['oedometric']['K0_closed_form']:.5f}, "
        f"Jaky 1 - sin φ = {summary['oedometric']['jaky_1_minus_sin_phi']:.5f})")
    write_json(summary, out / "summary.json")
    log(f"wrote {out}/ (CSV per test, drained.png, undrained.png, oedometric.png, summary.json)")
    return summary
