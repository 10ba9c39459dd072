"""Full Evesque trajectories against an independent integration: the law written again in
numpy (benchmarks/numpy_ref.py, from the paper's equations, no granjax code) and
integrated by scipy, on a drained, an undrained (through the bifurcation onto the
characteristic line) and an oedometric path, compared at every saved point. The suite
compiles without XLA's optimisation passes; users' programs keep them, so the same
comparison runs once more in a process with the passes on."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # the benchmarks package beside the tests
    sys.path.insert(0, str(ROOT))

#: the largest relative difference allowed (both integrations at tight tolerances agree
#: to about 1e-10)
TOL = 1e-8


def differences() -> dict:
    """``{path: {quantity: max |granjax - reference| / max |reference|}}``."""
    import granjax as gj
    from benchmarks.numpy_ref import drained_path, oedometric_path, undrained_path

    law = gj.EvesqueIsotropic()
    P = law.default_params()
    opts = gj.Options(rtol=1e-10, atol=1e-12, n_save=101)
    tight = dict(method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
    out = {}

    def rel(a, b):
        return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(np.asarray(b))))

    c = gj.check(gj.simulate(law, P, gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.2")),
                             gj.initial_state(p=100.0, e=0.72), opts)).columns()
    y = drained_path(P, 100.0, 0.72, **tight).sol(c["t"])
    out["drained"] = {"q": rel(c["q"], y[0] - 100.0), "epsv": rel(c["epsv"], 1e-3 * c["t"] + 2 * y[1]),
                      "e": rel(c["e"], y[2] - 1.0)}

    c = gj.check(gj.simulate(law, P, gj.program(gj.undrained(1e-3, "eps1 >= 0.2")),
                             gj.initial_state(p=100.0, e=0.8), opts)).columns()
    a, b = undrained_path(P, 100.0, 0.8, **tight)
    y = np.where(c["t"] <= a.t[-1], a.sol(np.minimum(c["t"], a.t[-1])), b.sol(np.maximum(c["t"], a.t[-1])))
    out["undrained"] = {"q": rel(c["q"], y[0] - y[1]), "p": rel(c["p"], (y[0] + 2 * y[1]) / 3),
                        "t_bifurcation": abs(float(c["t"][np.argmax(c["branch"] > 0)]) - a.t[-1]) / a.t[-1]}

    c = gj.check(gj.simulate(law, P, gj.program(gj.oedometric(1.0, "sig1 >= 2000")),
                             gj.initial_state(p=20.0, e=0.7), opts)).columns()
    y = oedometric_path(P, 20.0, 0.7, **tight).sol(c["t"])
    out["oedometric"] = {"sig3": rel(c["sig3"], y[1]), "eps1": rel(c["eps1"], y[2]), "e": rel(c["e"], y[3] - 1.0)}
    return out


def _assert_close(diffs):
    for path, by_q in diffs.items():
        for q, d in by_q.items():
            assert d < TOL, (path, q, d)


def test_evesque_trajectories_equal_an_independent_numpy_scipy_integration():
    _assert_close(differences())


def test_and_so_with_xlas_optimisation_passes_on():
    env = {k: v for k, v in os.environ.items() if k != "JAX_DISABLE_MOST_OPTIMIZATIONS"}
    env["GRANJAX_TEST_XLA_OPT"] = "1"
    done = subprocess.run([sys.executable, __file__], capture_output=True, text=True, env=env, cwd=ROOT,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    _assert_close(json.loads(done.stdout.strip().splitlines()[-1]))


if __name__ == "__main__":
    print(json.dumps(differences()))
