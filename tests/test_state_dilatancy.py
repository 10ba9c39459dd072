"""StateRowe: Rowe's law with a state-dependent zero-dilatancy ratio r_d = 1 + M exp(m_d psi)."""

import jax.numpy as jnp
import numpy as np
import pytest

import granjax as gj
from granjax.laws._stiffness import critical_specific_volume

STATE = gj.EvesqueIsotropic(nu_law=gj.StateRowe())
ROWE = gj.EvesqueIsotropic()
P = STATE.default_params()


@pytest.mark.parametrize("sigma", [[100.0, 100.0, 100.0], [250.0, 100.0, 100.0], [420.0, 150.0, 150.0]])
@pytest.mark.parametrize("v", [1.70, 1.85, 1.98])
def test_rowe_on_the_critical_state_line_and_for_m_d_zero(sigma, v):
    s = jnp.asarray(sigma)
    rowe = float(gj.Rowe().nu(P, s))
    assert float(gj.StateRowe().nu_state(dict(P, m_d=0.0), s, v)) == pytest.approx(rowe, rel=1e-14)
    v_cs = float(critical_specific_volume(P, float(np.mean(sigma))))
    assert float(gj.StateRowe().nu_state(P, s, v_cs)) == pytest.approx(rowe, rel=1e-14)
    psi = v - v_cs
    r_d = 1.0 + P["M"] * np.exp(P["m_d"] * psi)
    assert float(gj.StateRowe().nu_state(P, s, v)) == pytest.approx(sigma[0] / (2 * r_d * sigma[2]), rel=1e-14)


@pytest.mark.parametrize("e0", [0.65, 0.80, 0.95])
def test_dilatancy_at_the_origin_depends_on_density(e0):
    """Drained at the isotropic origin: depsv/deps1 = 1 - 1/r_d(psi0) (Rowe: M/(1+M))."""
    stage = gj.drained_triaxial(1e-3, "eps1 >= 0.1")
    _, deps, zone, _ = gj.response(STATE, P, stage, jnp.full(3, 100.0), 1.0 + e0)
    psi = 1.0 + e0 - float(critical_specific_volume(P, 100.0))
    r_d = 1.0 + P["M"] * np.exp(P["m_d"] * psi)
    assert int(zone) == 0
    assert float(deps.sum() / deps[0]) == pytest.approx(1.0 - 1.0 / r_d, rel=1e-12)


def test_loose_drained_sample_reaches_the_critical_state():
    """Under Rowe's nu a loose drained sample (e0 = 0.90 at s3 = 150 kPa) stops on
    s1/s3 = 1 + M above the critical state line; with the state-dependent ratio it goes on
    contracting to the critical state (psi -> 0, eta -> M'')."""
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 1.0"))
    ends = {}
    for name, law in (("rowe", ROWE), ("state", STATE)):
        c = gj.check(gj.simulate(law, dict(law.default_params()), prog, gj.initial_state(p=150.0, e=0.90)), prog).columns()
        psi = c["v"] - np.asarray(critical_specific_volume(P, c["p"]))
        ends[name] = (float(psi[-1]), float(c["eta"][-1]), float(np.max(np.diff(c["epsv"]))))
    assert ends["rowe"][0] > 0.01                      # stalls above the critical state line
    assert abs(ends["state"][0]) < 2e-3 and ends["state"][1] == pytest.approx(1.2, abs=2e-3)
    assert ends["state"][2] >= 0.0                     # contracting all the way


def test_undrained_stage_continues_through_for_a_moving_characteristic_ratio():
    """The paper's rule follows a fixed ratio reached; with r_d moving the rule does not
    apply, so an undrained stage continues through (branch 2), with finite stresses."""
    assert not STATE.follows_characteristic_line() and ROWE.follows_characteristic_line()
    prog = gj.program(gj.undrained(1e-3, "eps1 >= 0.1", branch="characteristic"))
    c = gj.check(gj.simulate(STATE, P, prog, gj.initial_state(p=150.0, e=0.70)), prog).columns()
    assert not np.any(c["branch"] == 1) and np.any(c["branch"] == 2)
    assert np.all(np.isfinite(c["p"])) and abs(c["p"][-1] - 150.0) < 1e-6   # isotropic law: dp = 0 undrained
