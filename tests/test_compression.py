"""evesque_compression: Evesque's law with a compression zone.

Increments that do not raise the stress ratio get the skeleton's own compressibility
(Bauer's law in p and e); ratio-raising ones the isotropic law's response plus the
difference, a rank-one term, so the zones meet continuously. Checked against closed
forms at single states, along paths (loose, dense, reversals, unloading), and by finite
differences for the gradients."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import granjax as gj
from granjax.laws._registry import make_law

LAW = make_law("evesque_compression")
ISO = make_law("evesque")
P = dict(LAW.default_params(), lam_c=0.015, n_c=0.15, k_c=4.0)
LOADING, UNLOADING, PROPORTIONAL = 0, 2, 3
V = jnp.asarray(1.85)


def _strain_stage(deps):
    """Strain control along ``deps`` (all three strains prescribed)."""
    return gj.rows(S=jnp.zeros((3, 3)), E=jnp.eye(3), b=jnp.asarray(deps, dtype=float), until="t >= 1")


def _zone_stiffness(zones, k):
    """``D`` of zone entry ``k``: ``dsig = D deps`` from ``A dsig + B deps = 0``."""
    return -jnp.linalg.solve(zones.A[k], zones.B[k])


@pytest.mark.parametrize("nu_law,stiffness", [("rowe", "density"), ("state_rowe", "hyperbolic")])
@pytest.mark.parametrize("e0,p0", [(0.95, 100.0), (0.70, 100.0), (0.80, 300.0)])
def test_drained_response_is_the_isotropic_laws(nu_law, stiffness, e0, p0):
    """A drained increment at constant s3 raises the ratio (n . dsig = ds1): the loading
    zone's column for it is (1, -nu, -nu)/E, and the trajectories agree (dense ones
    through their peak and softening)."""
    law, iso = (make_law(n, nu=nu_law, stiffness=stiffness) for n in ("evesque_compression", "evesque"))
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.15"))
    s0 = gj.initial_state(p=p0, e=e0)
    a = gj.check(gj.simulate(law, dict(law.default_params(), lam_c=0.015, k_c=4.0), prog, s0), prog).columns()
    b = gj.check(gj.simulate(iso, iso.default_params(), prog, s0), prog).columns()
    assert np.all(a["zone"][1:] == LOADING)
    for k in ("q", "p", "epsv", "e"):
        np.testing.assert_allclose(a[k], b[k], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("r", [1.0, 1.6, 2.2, 2.8])
def test_the_zones_meet_continuously_on_their_boundary(r):
    """On the boundary n . D_c deps = 0 both zones give the same stress increment; either
    side, the admissible zone is the one the criterion names, and the response changes by
    O(distance) across it."""
    sigma = jnp.asarray([100.0 * r, 100.0, 100.0])
    z = LAW.zones(P, sigma, V, None)
    D_load, D_comp = _zone_stiffness(z, 0), _zone_stiffness(z, z.A.shape[0] - 1)
    m = z.g_eps[0, 2]
    # a boundary direction: a compressive increment with m . deps = 0 (and positive work)
    base = jnp.asarray([1.0, 0.3, 0.3])
    t = jnp.asarray([0.0, 1.0, -1.0]) if r == 1.0 else jnp.asarray([0.0, 1.0, 1.0])
    on = base - (m @ base) / (m @ t) * t if r != 1.0 else jnp.asarray([1.0, 1.0, 1.0])
    assert abs(float(m @ on)) < 1e-12
    a, b = D_load @ on, D_comp @ on
    np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10 * float(jnp.linalg.norm(a)))
    side = jnp.asarray([1.0, -0.5, -0.5])  # the axial compression raises the ratio
    assert float(m @ side) > 0
    for eps, zone in ((1e-4, LOADING), (-1e-4, PROPORTIONAL))[: 1 if r == 1.0 else 2]:  # (q = 0: extension below)
        d = on + eps * side
        dsig, _, got, n_adm = gj.response(LAW, P, _strain_stage(d), sigma, V)
        assert int(got) == zone and (int(n_adm) == 1 or r == 1.0)  # (at q = 0 unloading admits any increment too)
        assert float(jnp.linalg.norm(dsig - a)) < 1e-3 * float(jnp.linalg.norm(a)) * 10


def test_with_the_compression_stiffness_equal_to_E_the_law_is_eq2():
    """E_c = E (K = E/(3 (1 - 2 nu))) makes both zones Eq. (2)'s."""

    class Same(type(LAW)):
        def compression_stiffness(self, params, sigma, v):
            return self.stiffness.stiffness(params, sigma, v)

    law = Same()
    for r in (1.0, 1.7, 2.5):
        sigma = jnp.asarray([100.0 * r, 100.0, 100.0])
        z = law.zones(P, sigma, V, None)
        iso = ISO.zones(ISO.default_params(), sigma, V, None)
        np.testing.assert_allclose(z.A[0], iso.A[0], atol=1e-12)
        np.testing.assert_allclose(z.A[-1], iso.A[0], atol=1e-12)
        np.testing.assert_allclose(z.B[-1], iso.B[0], rtol=1e-12)


@pytest.mark.parametrize("e", [0.7, 0.95])
@pytest.mark.parametrize("p", [20.0, 100.0, 400.0])
def test_isotropic_compression_is_the_compression_laws(p, e):
    """deps_v/dp = 1/K = e/(1+e) lam_c (p/p_ref)^n_c exp(k_c (v - Gamma))/p, isotropic strain."""
    sigma, v = jnp.full(3, p), jnp.asarray(1.0 + e)
    stage = gj.isotropic(1.0, "p >= 1e9")
    dsig, deps, zone, _ = gj.response(LAW, P, stage, sigma, v)
    inv_K = e / (1 + e) * P["lam_c"] * (p / P["p_ref"]) ** P["n_c"] * np.exp(P["k_c"] * (1 + e - P["Gamma"])) / p
    assert float(jnp.sum(deps) / jnp.mean(dsig)) == pytest.approx(inv_K, rel=1e-10)
    np.testing.assert_allclose(deps, deps[0], rtol=1e-10)
    assert int(zone) in (LOADING, PROPORTIONAL)  # the boundary: both give this


def test_oedometric_K0_is_eq9_and_its_stiffness_the_compression_laws():
    prog = gj.program(gj.oedometric(5.0, "sig1 >= 10000"))
    s0 = gj.initial_state(p=100.0, e=0.7)
    tr = gj.check(gj.simulate(LAW, P, prog, s0), prog)
    a = tr.columns()
    b = gj.check(gj.simulate(ISO, ISO.default_params(), prog, s0), prog).columns()
    K0 = a["sig3"][-1] / a["sig1"][-1]
    K0_eq9 = float(gj.oedometric_K0_rowe(P["M"]))
    assert K0 == pytest.approx(K0_eq9, abs=5e-3) and b["sig3"][-1] / b["sig1"][-1] == pytest.approx(K0_eq9, abs=5e-3)
    # Eq. 9's K0 is the fixed point: there the oedometric increment keeps the ratio exactly
    at = jnp.asarray([200.0, 200.0 * K0_eq9, 200.0 * K0_eq9])
    dsig, _, _, _ = gj.response(LAW, P, gj.oedometric(1.0, "sig1 >= 1e9"), at, jnp.asarray(1.7))
    assert float(dsig[2] / dsig[0]) == pytest.approx(K0_eq9, rel=1e-10)
    # there (a proportional path, the zones' boundary): ds1/deps1 = 3 K (1 - nu)/(1 + nu)
    _, deps, _, _ = gj.response(LAW, P, gj.oedometric(1.0, "sig1 >= 1e9"), at, jnp.asarray(1.7))
    nu = float(LAW.nu(P, at, jnp.asarray(1.7)))
    K = 1.0 / float(LAW.compressibility(P, at, jnp.asarray(1.7)))
    assert float(dsig[0] / deps[0]) == pytest.approx(3 * K * (1 - nu) / (1 + nu), rel=1e-10)


def test_undrained_slope_at_the_isotropic_state():
    """dq/dp = -3/(E_c/E - 1) at r = 1 (with nu_c = nu): p falls from the start."""
    sigma, prm = jnp.full(3, 100.0), dict(P, E_ref=20000.0)
    dsig, deps, zone, _ = gj.response(LAW, prm, gj.undrained(1e-3, "eps1 >= 1"), sigma, V)
    E = float(LAW.stiffness.stiffness(prm, sigma, V))
    Ec = float(LAW.compression_stiffness(prm, sigma, V))
    dq, dp = float(dsig[0] - dsig[2]), float(jnp.mean(dsig))
    assert int(zone) == LOADING and Ec > E
    assert dq / dp == pytest.approx(-3.0 / (Ec / E - 1.0), rel=1e-9)
    assert abs(float(jnp.sum(deps))) < 1e-15


@pytest.mark.parametrize("e0", [0.95, 0.75])
def test_undrained_paths_of_loose_and_dense_samples(e0):
    """Both lose mean pressure and then climb past the phase transformation; the loose
    one's q peaks and falls with p first (static liquefaction), the dense one's does not."""
    law = make_law("evesque_compression", nu="state_rowe", stiffness="hyperbolic")
    prm = dict(law.default_params(), lam_c=0.015, n_c=0.15, k_c=4.0, E_ref=19000.0, n=0.7, k_E=3.3, Gamma=1.97,
               m_d=1.5, M=2.44, k_p=3.1, a_E=1.7)
    prog = gj.program(gj.undrained(1e-3, "eps1 >= 0.15"))
    tr = gj.check(gj.simulate(law, prm, prog, gj.initial_state(p=200.0, e=e0)), prog)
    c = tr.columns()
    assert np.all(np.asarray(tr.status) == 0)
    np.testing.assert_allclose(c["epsv"], 0.0, atol=1e-9)
    k = int(np.argmin(c["p"]))
    assert c["p"][k] < 0.8 * c["p"][0] and 0 < k < len(c["p"]) - 1
    assert c["p"][-1] > c["p"][k] and c["q"][-1] > c["q"][k]  # climbing
    peak = int(np.argmax(c["q"][: k + 1]))
    if e0 > 0.9:
        assert c["q"][peak] > 1.05 * c["q"][k]  # q fell before the phase transformation
    else:
        assert np.all(np.diff(c["q"]) > -1e-6 * np.max(c["q"]))


def test_undrained_reversal_and_cycles_keep_volume_and_stay_finite():
    prog = gj.program(gj.undrained(1e-3, "eps1 >= 0.004"), gj.undrained(-1e-3, "eps1 <= -0.004"),
                      gj.undrained(1e-3, "eps1 >= 0.004"))
    for e0 in (0.95, 0.70):
        tr = gj.check(gj.simulate(LAW, P, prog, gj.initial_state(p=100.0, e=e0)), prog)
        c = tr.columns()
        assert np.all(np.isfinite(c["p"])) and np.all(c["p"] > 0)
        np.testing.assert_allclose(c["epsv"], 0.0, atol=1e-9)
        assert np.all(np.asarray(tr.status) == 0)
        assert UNLOADING in set(c["zone"][c["stage"] == 1].tolist())


def test_unloading_from_oedometric_and_isotropic_states_is_the_unloading_zone():
    prog = gj.program(gj.oedometric(2.0, "sig1 >= 400"), gj.oedometric(-2.0, "sig1 <= 50"))
    c = gj.check(gj.simulate(LAW, P, prog, gj.initial_state(p=20.0, e=0.8)), prog).columns()
    assert set(c["zone"][c["stage"] == 0][1:].tolist()) <= {LOADING, PROPORTIONAL}
    assert np.all(c["zone"][c["stage"] == 1][1:] == UNLOADING)
    prog = gj.program(gj.isotropic(2.0, "p >= 400"), gj.isotropic(-2.0, "p <= 100"))
    c = gj.check(gj.simulate(LAW, P, prog, gj.initial_state(p=50.0, e=0.8)), prog).columns()
    assert np.all(c["zone"][c["stage"] == 1][1:] == UNLOADING)
    assert np.all(np.diff(c["epsv"][c["stage"] == 1]) < 0)


def test_nu_c_max_below_the_K0_state_is_an_error():
    with pytest.raises(ValueError, match="nu_c_max = 0.31 must be above nu at the oedometric K0 state"):
        LAW.check_param_values(dict(P, nu_c_max=0.31))


def test_gradients_of_an_undrained_path_match_finite_differences():
    prog = gj.program(gj.undrained(1e-3, "eps1 >= 0.03"))
    s0 = gj.initial_state(p=100.0, e=0.9)
    opts = gj.Options(rtol=1e-10, atol=1e-12, adjoint="forward")

    def p_end(lam_c, k_c):
        return gj.simulate(LAW, dict(P, lam_c=lam_c, k_c=k_c), prog, s0, opts).final("p")

    base = (0.015, 4.0)
    got = jax.jacfwd(p_end, argnums=(0, 1))(*base)
    for i, h in enumerate((1e-5, 1e-4)):
        up, dn = list(base), list(base)
        up[i] += h
        dn[i] -= h
        fd = (float(p_end(*up)) - float(p_end(*dn))) / (2 * h)
        assert float(got[i]) == pytest.approx(fd, rel=2e-4)
    assert float(got[0]) > 0  # a more compressible skeleton loses less pressure


def test_a_fit_holds_the_compression_parameters_no_drained_test_sees():
    """Drained tests never enter the compression zone, so their residuals do not depend on
    lam_c: the fit leaves it at its start exactly (the optimiser's scaling once let
    round-off move it) and says so, with no standard error, while M is recovered."""
    from granjax.calibration._report import parameter_flags

    true = dict(P, M=2.3)
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.08"))
    c = gj.check(gj.simulate(LAW, true, prog, gj.initial_state(p=100.0, e=0.75))).columns()
    test = gj.LabTest(id="T1", kind="drained", p0=100.0, e0=0.75,
                      data={k: np.asarray(c[k]) for k in ("eps1", "epsv", "q", "p")})
    res = gj.fit(LAW, [test], free=("M", "lam_c"), start=dict(P, M=2.0, lam_c=0.04), n_points=20, log=None,
                 evaluate_tests=False)
    assert res.params["M"] == pytest.approx(2.3, rel=1e-6)
    assert res.params["lam_c"] == pytest.approx(0.04, rel=1e-12)  # the start, through the bounded map and back
    assert res.diagnostics["not_informed"] == ["lam_c"] and np.isnan(res.se["lam_c"]) and np.isfinite(res.se["M"])
    flags = parameter_flags(res.diagnostics, "lam_c")  # fit.json's, the report's and the console's note
    assert flags["not_informed"] and "not informed by the fitted tests" in flags["se_note"]
    assert parameter_flags(res.diagnostics, "M") == {}
