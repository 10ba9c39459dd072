"""Responses along ordinary but non-monotonic programs: unloading swells,
an undrained reversal keeps its rows, loose undrained samples reach the characteristic
line, and the strain-induced anisotropy keeps Jaky's K0."""

import jax.numpy as jnp
import numpy as np
import pytest

import granjax as gj

LAW = gj.EvesqueIsotropic()
PARAMS = LAW.default_params()
UNLOADING = 2  # the zone number of the unloading zone


def _stage_cols(tr, k):
    c = tr.columns()
    return {name: col[c["stage"] == k] for name, col in c.items()}


def test_isotropic_unloading_swells_in_the_unloading_zone():
    """examples/isotropic.toml: 50 -> 400 -> 100 kPa. The unloading branch must swell
    (eps_v falls) with the stiffer unloading zone, not compact in the extension zone."""
    prog = gj.program(gj.isotropic(2.0, "p >= 400"), gj.isotropic(-2.0, "p <= 100"))
    tr = gj.check(gj.simulate(LAW, PARAMS, prog, gj.initial_state(p=50.0, e=0.85)), prog)
    load, unload = _stage_cols(tr, 0), _stage_cols(tr, 1)
    assert np.all(load["zone"] == 0)
    assert np.all(unload["zone"][1:] == UNLOADING)
    assert np.all(np.diff(unload["epsv"]) < 0)  # swelling all the way
    # elastic and stiffer: the unloading branch recovers less than the loading strain
    swell = load["epsv"][-1] - unload["epsv"][-1]
    assert 0 < swell < load["epsv"][-1]
    # closed form of the unloading zone: depsv = 3 (1 - 2 nu_u) dp / E_u, E_u = k_u E_ref (p/p_ref)^n
    P = {k: float(v) for k, v in PARAMS.items()}
    n, pr = P["n"], P["p_ref"]
    expect = 3 * (1 - 2 * P["nu_u"]) / (P["k_u"] * P["E_ref"]) * pr**n * (400**(1 - n) - 100**(1 - n)) / (1 - n)
    assert swell == pytest.approx(expect, rel=1e-4)  # (log strain; v changes by < 1e-3)


@pytest.mark.parametrize("sigma", [(150.0, 100.0, 100.0), (100.0, 100.0, 100.0), (70.0, 100.0, 100.0)])
def test_proportional_unloading_swells_at_any_stress_ratio(sigma):
    sigma = jnp.asarray(sigma)
    stage = gj.rows(S=jnp.diag(jnp.ones(3)), E=jnp.zeros((3, 3)), b=-sigma / 100.0, until="t >= 1")
    dsig, deps, zone, n_adm = gj.response(LAW, PARAMS, stage, sigma, jnp.asarray(1.8))
    assert int(zone) == UNLOADING and int(n_adm) == 1
    assert float(jnp.sum(deps)) < 0


def test_drained_extension_from_the_isotropic_state_is_extension_loading():
    """The fix for isotropic unloading leaves extension loading at q = 0 alone."""
    stage = gj.drained_extension(1e-3, "eps1 <= -0.01")
    dsig, deps, zone, _ = gj.response(LAW, PARAMS, stage, jnp.full(3, 100.0), jnp.asarray(1.8))
    assert int(zone) == 1
    # compaction at the origin of extension: depsv/deps1 = 1 - 2 nu_ext = -M
    assert float(jnp.sum(deps) / deps[0]) == pytest.approx(-float(PARAMS["M"]), rel=1e-12)


def test_undrained_reversal_keeps_volume_and_does_not_bifurcate():
    """Undrained to eps1 = 0.002, then undrained to eps1 <= -0.01: the path unloads, crosses
    q = 0 into extension loading and must stay undrained with p > 0; the bifurcation rule
    fires only at the characteristic state of the zone in use."""
    prog = gj.program(gj.undrained(1e-3, "eps1 >= 0.002"), gj.undrained(-1e-3, "eps1 <= -0.01"))
    tr = gj.check(gj.simulate(LAW, PARAMS, prog, gj.initial_state(p=100.0, e=0.75)), prog)
    c = tr.columns()
    assert np.max(np.abs(c["epsv"])) < 1e-9
    assert np.min(c["p"]) > 0
    back = _stage_cols(tr, 1)
    assert set(np.unique(back["zone"]).tolist()) >= {UNLOADING, 1}  # unloading, then extension loading
    assert np.min(back["q"]) < 0
    # the characteristic state in extension is s3/s1 = 1 + M: the rule switches there, not before
    r_ext = back["sig3"] / back["sig1"]
    on = back["branch"] == 1
    if np.any(on):
        np.testing.assert_allclose(r_ext[on], 1.0 + float(PARAMS["M"]), rtol=1e-7)
    assert np.all(r_ext[back["branch"] == 0] <= (1.0 + float(PARAMS["M"])) * (1 + 1e-7))


def test_cyclic_undrained_program_stays_undrained():
    stages = []
    for k in range(2):
        stages += [gj.undrained(1e-3, "eps1 >= 0.0015"), gj.undrained(-1e-3, "eps1 <= -0.0015")]
    prog = gj.program(*stages)
    tr = gj.check(gj.simulate(LAW, PARAMS, prog, gj.initial_state(p=100.0, e=0.75)), prog)
    c = tr.columns()
    assert np.max(np.abs(c["epsv"])) < 1e-9 and np.min(c["p"]) > 50.0
    assert np.all(c["branch"] == 0)


@pytest.mark.parametrize("e0", [0.95, 1.00])
def test_loose_undrained_sample_reaches_the_characteristic_line(e0):
    """psi0 > 0 (looser than critical): the isotropic law's undrained path is vertical and
    must reach q = M'' p (r = 1 + M), not stall below it (without the residual stiffness it stopped at
    eta = 1.064 < M'' = 1.2 for e0 = 0.95, from eps1 = 4 % to 20 %). Past the loose knee
    the residual stiffness carries it on; E and 1 - 2 nu vanish together on the line."""
    from granjax.laws._stiffness import state_parameter

    s0 = gj.initial_state(p=100.0, e=e0)
    assert float(state_parameter(PARAMS, s0.sigma, s0.v)) > 0.04
    prog = gj.program(gj.undrained(1e-3, "eps1 >= 0.2"))
    tr = gj.check(gj.simulate(LAW, PARAMS, prog, s0), prog)
    c = tr.columns()
    M = float(PARAMS["M"])
    M2 = 3 * M / (M + 3)
    np.testing.assert_allclose(c["p"], 100.0, rtol=1e-7)  # vertical
    assert np.all(np.diff(c["eta"]) > -1e-7)
    at4 = np.argmax(c["eps1"] >= 0.04)
    assert c["eta"][-1] - c["eta"][at4] > 0.02  # still moving after 4 % (the old law had stalled)
    assert c["eta"][-1] == pytest.approx(M2, rel=2e-3)  # onto the line
    assert np.all(c["eta"] <= M2 * (1 + 1e-9))


def test_loose_undrained_sample_with_induced_anisotropy_loses_pressure_onto_the_line():
    law = gj.EvesqueInducedAnisotropy()
    P = dict(law.default_params(), delta_inf=0.7, xi0=0.001)
    s0 = gj.initial_state(p=100.0, e=0.95)
    prog = gj.program(gj.undrained(1e-3, "eps1 >= 0.2"))
    c = gj.check(gj.simulate(law, P, prog, s0), prog).columns()
    M = float(P["M"])
    assert c["p"][-1] < 0.7 * c["p"][0]  # the loss of mean pressure of a loose sand (61 kPa)
    assert c["eta"][-1] == pytest.approx(3 * M / (M + 3), rel=1e-4)  # onto q = M'' p


def test_loose_drained_sample_keeps_its_properties():
    """The loose-state change keeps the drained law: dilatancy M/(1+M) at the origin, a
    contracting sample hardening to r = 1 + M with vanishing dilatancy (the critical state
    at large strain). How far it contracts towards psi = 0 depends on k_res (k_res -> 0:
    all the way, as without the residual stiffness, at the price of the undrained stall)."""
    from granjax.laws._stiffness import state_parameter

    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.4"))
    tr = gj.check(gj.simulate(LAW, PARAMS, prog, gj.initial_state(p=100.0, e=0.95)), prog)
    c = tr.columns()
    M = float(PARAMS["M"])
    psi = [float(state_parameter(PARAMS, tr.sigma[k], tr.v[k])) for k in (0, int(np.sum(tr.valid)) - 1)]
    assert psi[0] > 0.04 and 0 < psi[1] < psi[0] - 0.005  # contracted towards the critical state line
    assert np.all(np.diff(c["epsv"]) > -1e-9)  # and contracted all along
    de = np.gradient(c["epsv"], c["eps1"])
    _, deps, _, _ = gj.response(LAW, PARAMS, prog.stages[0], tr.sigma[0], tr.v[0])
    assert float(jnp.sum(deps) / deps[0]) == pytest.approx(M / (1 + M), rel=1e-12)
    assert np.all(np.diff(c["q"]) > -1e-6 * c["q"][1:])  # no peak in a loose sample (dense-output round-off)
    assert (c["sig1"] / c["sig3"])[-1] == pytest.approx(1 + M, rel=2e-3)
    assert abs(de[-1]) < 2e-2 * de[0]


@pytest.mark.parametrize("delta_inf", [0.0, 0.5, 0.7])
def test_induced_anisotropy_keeps_jaky_K0(delta_inf):
    """Oedometric K0 at s1/s1,0 = 100 is the isotropic law's (0.500 for M = 2 with the
    corrected Rowe law) whatever the induced anisotropy (the paper's remark 3)."""
    law = gj.EvesqueInducedAnisotropy()
    P = dict(law.default_params(), delta_inf=delta_inf, xi0=0.001)
    prog = gj.program(gj.oedometric(5.0, "sig1 >= 10000"))
    tr = gj.check(gj.simulate(law, P, prog, gj.initial_state(p=100.0, e=0.7)), prog)
    c = tr.columns()
    K0 = c["sig3"][-1] / c["sig1"][-1]
    iso = gj.check(gj.simulate(LAW, PARAMS, prog, gj.initial_state(p=100.0, e=0.7)), prog).columns()
    assert K0 == pytest.approx(iso["sig3"][-1] / iso["sig1"][-1], rel=1e-6)
    assert K0 == pytest.approx(float(gj.oedometric_K0_rowe(P["M"])), abs=5e-3)
