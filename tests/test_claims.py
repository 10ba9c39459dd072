"""SPEC §9 claims for the Evesque law, asserted as numbers against closed forms."""

import jax.numpy as jnp
import numpy as np
import pytest

import granjax as gj
from granjax.laws._nu import dilatancy_at_origin

M_VALUES = (1.0, 2.0, 3.0)


@pytest.fixture(scope="module")
def law():
    return gj.EvesqueIsotropic()


@pytest.mark.parametrize("M", M_VALUES)
@pytest.mark.parametrize("s3", (20.0, 100.0, 400.0))
@pytest.mark.parametrize("e0", (0.65, 0.80, 0.98))
def test_contraction_at_origin_is_M_over_1_plus_M(law, M, s3, e0):
    """Point v: depsv/deps1 = M/(1+M) at the isotropic origin, whatever s3 and density."""
    params = dict(law.default_params(), M=M)
    stage = gj.drained_triaxial(1e-3, "eps1 >= 0.1")
    _, deps, zone, _ = gj.response(law, params, stage, jnp.full(3, s3), 1.0 + e0)
    assert int(zone) == 0
    assert float(deps.sum() / deps[0]) == pytest.approx(M / (1 + M), abs=1e-12)


def test_contraction_limit_along_a_trajectory(law):
    """As q -> 0 along a simulated drained path the secant dilatancy tends to M/(1+M)."""
    params = law.default_params()
    prog = gj.program(gj.drained_triaxial(1e-6, "eps1 >= 1e-5"))
    tr = gj.check(gj.simulate(law, params, prog, gj.initial_state(p=100.0, e=0.75)), prog)
    c = tr.columns()
    slope = c["epsv"][1:] / c["eps1"][1:]
    M = params["M"]
    assert abs(slope[0] - M / (1 + M)) < abs(slope[-1] - M / (1 + M)) + 1e-15
    assert slope[0] == pytest.approx(M / (1 + M), rel=1e-4)


@pytest.mark.parametrize("M", M_VALUES)
def test_characteristic_state_zero_volume_change(law, M):
    """depsv = 0 exactly where s1/s3 = 1 + M; contraction before, dilation after."""
    params = dict(law.default_params(), M=M)
    prog = gj.program(gj.drained_triaxial(1e-3, f"r >= {1 + M}"))
    tr = gj.check(gj.simulate(law, params, prog, gj.initial_state(p=100.0, e=0.68)), prog)
    sig_end = tr.sigma[np.asarray(tr.valid)][-1]
    v_end = tr.final("v")
    assert float(sig_end[0] / sig_end[2]) == pytest.approx(1 + M, abs=1e-9)
    stage = prog.stages[0]
    _, deps, _, _ = gj.response(law, params, stage, sig_end, v_end)
    assert abs(float(deps.sum() / deps[0])) < 1e-9
    for r, sign in ((0.9 * (1 + M), 1.0), (1.1 * (1 + M), -1.0)):
        _, deps, _, _ = gj.response(law, params, stage, jnp.array([r * 100.0, 100.0, 100.0]), 1.68)
        assert np.sign(float(deps.sum())) == sign
    # and the volume is at its minimum there along the trajectory
    c = tr.columns()
    assert np.argmax(c["epsv"]) >= len(c["epsv"]) - 2


def test_stress_ratio_peaks_with_dilatancy(law):
    """Point vi: the maximum of s1/s3 coincides with the maximum of the dilatancy K."""
    params = law.default_params()
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.08"))
    tr = gj.check(gj.simulate(law, params, prog, gj.initial_state(p=100.0, e=0.68),
                              gj.Options(n_save=801)), prog)
    c = tr.columns()
    r = c["sig1"] / c["sig3"]
    K = -np.gradient(c["epsv"], c["eps1"])
    i_r, i_K = np.argmax(r), np.argmax(K[1:-1]) + 1
    assert abs(c["eps1"][i_r] - c["eps1"][i_K]) <= 2 * (c["eps1"][1] - c["eps1"][0])
    # and K = 2 nu - 1 = r/(1+M) - 1 at every point (Rowe)
    _, deps, _, _ = gj.response(law, params, prog.stages[0], tr.sigma[i_r], tr.v[i_r])
    assert float(-deps.sum() / deps[0]) == pytest.approx(r[i_r] / (1 + params["M"]) - 1, rel=1e-10)


@pytest.fixture(scope="module")
def undrained_dense(law):
    params = law.default_params()
    out = {}
    for branch in ("characteristic", "through"):
        prog = gj.program(gj.undrained(1e-3, "eps1 >= 0.03", branch=branch))
        out[branch] = (prog, gj.check(gj.simulate(law, params, prog, gj.initial_state(p=100.0, e=0.70)), prog))
    return params, out


def test_undrained_vertical_then_characteristic_line(undrained_dense):
    params, out = undrained_dense
    M2 = float(gj.M_triaxial(params["M"]))
    c = out["characteristic"][1].columns()
    pre, post = c["branch"] == 0, c["branch"] == 1
    assert pre.sum() > 10 and post.sum() > 10
    # dp = 0 until eta = M''
    assert np.max(np.abs(c["p"][pre] - 100.0)) < 1e-9
    assert c["eta"][pre][-1] == pytest.approx(M2, abs=1e-9)
    assert np.all(c["eta"][pre][:-1] < M2)
    # then eta = M'' (q = M s3) with p rising for a dense state
    np.testing.assert_allclose(c["eta"][post], M2, atol=1e-9)
    np.testing.assert_allclose(c["q"][post], params["M"] * c["sig3"][post], rtol=1e-10)
    assert np.all(np.diff(c["p"][post]) > 0)
    np.testing.assert_allclose(c["epsv"], 0.0, atol=1e-10)
    # excess pore pressure = -(Δs3) at constant total cell pressure
    np.testing.assert_allclose(c["u_excess"], 100.0 - c["sig3"], atol=1e-9)


def test_undrained_through_branch_stays_vertical(undrained_dense):
    _, out = undrained_dense
    c = out["through"][1].columns()
    assert set(np.unique(c["branch"]).astype(int)) == {0, 2}
    np.testing.assert_allclose(c["p"], 100.0, atol=1e-8)
    c2 = out["characteristic"][1].columns()
    assert c2["q"][-1] > 3 * c["q"][-1]


@pytest.mark.parametrize("M", (1.2, 2.0, 3.0, 4.5))
def test_oedometric_K0(M):
    law = gj.EvesqueIsotropic()
    params = dict(law.default_params(), M=M)
    prog = gj.program(gj.oedometric(10.0, "sig1 >= 10000"))
    tr = gj.check(gj.simulate(law, params, prog, gj.initial_state(p=100.0, e=0.8)), prog)
    K0 = float(tr.final("sig3") / tr.final("sig1"))
    expected = float(gj.oedometric_K0_rowe(M))
    assert K0 == pytest.approx(expected, abs=1e-4)
    if M == 2.0:
        assert expected == pytest.approx(0.5, abs=1e-15)
        assert K0 == pytest.approx(0.5, abs=1e-4)


def test_K0_near_jaky():
    """(1+sqrt(9+8M))/(4(1+M)) against 1 - sin(phi): 0.5 at 30°, 0.442 at 35°, 0.3885 at 40°."""
    for phi, value in ((30.0, 0.5), (35.0, 0.442), (40.0, 0.3885)):
        K0 = float(gj.oedometric_K0_rowe(gj.rowe_M_from_phi(phi)))
        assert K0 == pytest.approx(value, abs=6e-4)
        assert abs(K0 - (1 - np.sin(np.deg2rad(phi)))) < 0.035


def test_anisotropic_undrained_slope():
    """Evesque aniso with constant alpha, nu', nu'': dq/dp from SPEC §2 (derived from Eq. 1)."""
    law = gj.EvesqueAnisotropic(stiffness=gj.PowerStiffness())
    params = dict(law.default_params(), alpha=1.0, nu_prime=0.30, nu_dprime=0.28)
    prog = gj.program(gj.undrained(1e-4, "eps1 >= 0.002"))
    tr = gj.check(gj.simulate(law, params, prog, gj.initial_state(p=100.0, e=0.8)), prog)
    stage = prog.stages[0]
    idx = np.flatnonzero(np.asarray(tr.valid) & (np.asarray(tr.branch) == 0))
    assert len(idx) > 20
    slopes = []
    for i in idx[::10]:
        dsig, deps, _, _ = gj.response(law, params, stage, tr.sigma[i], tr.v[i])
        dq, dp = dsig[0] - dsig[2], dsig.sum() / 3
        nu = float(law.nu(params, tr.sigma[i]))
        expected = gj.undrained_slope_anisotropic(nu, 0.30, 0.28, 1.0)
        assert float(dq / dp) == pytest.approx(float(expected), rel=1e-9)
        assert abs(float(deps.sum())) < 1e-14
        slopes.append(float(dq / dp))
    # the path is not vertical: p changes
    assert abs(float(tr.final("p")) - 100.0) > 1.0
    # the printed Eq. (7) gives another slope: show they differ here
    nu = float(law.nu(params, tr.sigma[idx[0]]))
    a, n1, n2 = 1.0, 0.30, 0.28
    printed = -3 * (1 + a - 2 * nu - n1 - n2) / (2 * (1 - a - 2 * nu + n1 + n2))
    assert abs(printed - slopes[0]) > 1e-3 * abs(slopes[0])


def test_anisotropic_reduces_to_isotropic():
    iso = gj.EvesqueIsotropic()
    aniso = gj.EvesqueAnisotropic()
    params = iso.default_params()
    sigma = jnp.array([220.0, 100.0, 100.0])
    nu = float(iso.nu(params, sigma))
    pa = dict(aniso.default_params(), alpha=1.0, nu_prime=nu, nu_dprime=nu)
    for stage in (gj.drained_triaxial(1e-3, "eps1 >= 0.1"), gj.undrained(1e-3, "eps1 >= 0.1"),
                  gj.oedometric(1.0, "sig1 >= 500")):
        a = gj.response(iso, params, stage, sigma, 1.75)
        b = gj.response(aniso, pa, stage, sigma, 1.75)
        np.testing.assert_allclose(a[0], b[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(a[1], b[1], rtol=1e-12, atol=1e-15)
    # and in a drained test at constant s3 only C0 and nu matter: any alpha, nu', nu''
    st = gj.drained_triaxial(1e-3, "eps1 >= 0.1")
    a = gj.response(iso, params, st, sigma, 1.75)
    b = gj.response(aniso, dict(pa, nu_prime=0.1), st, sigma, 1.75)
    np.testing.assert_allclose(a[1][0], b[1][0], rtol=1e-12)


# --- the paper's remarks 1-5 (oedometric K0 and the anisotropic response) -------------------
@pytest.mark.parametrize("nu_law, extra", [(gj.PowerNu(), dict(beta_lo=1.6, beta_hi=1.6)),
                                           (gj.PowerNu(), dict(beta_lo=0.7, beta_hi=1.3))])
def test_remark1_any_nu_law_has_an_oedometric_asymptote(nu_law, extra):
    """Remark 1: not Rowe, yet an asymptotic K0 exists, at the fixed point of Eq. (9)."""
    from granjax.paper._runs import oedometric_K0, oedometric_K0_fixed_point

    law = gj.EvesqueIsotropic(nu_law=nu_law)
    P = dict(law.default_params(), **extra)
    fixed = oedometric_K0_fixed_point(lambda K: float(nu_law.nu(P, jnp.array([1.0, K, K]))))
    assert abs(fixed - float(gj.oedometric_K0_rowe(P["M"]))) > 0.02  # not Rowe's number
    assert oedometric_K0(law, P) == pytest.approx(fixed, abs=1e-3)


def test_remark2_hostun_deviation_keeps_K0():
    """Remark 2: leaving Rowe above s3/s1 = 0.6 changes the dilatancy at the origin, not K0."""
    from granjax.paper._runs import oedometric_K0

    law = gj.EvesqueIsotropic(nu_law=gj.BrokenRowe())
    for beta in (0.4, 2.5):
        P = dict(law.default_params(), beta_hi=beta, x_break=0.6)
        origin = float(dilatancy_at_origin(law.nu_law, P))
        assert abs(origin - 2.0 / 3.0) > 0.05  # the origin is not Rowe's M/(1+M)
        assert oedometric_K0(law, P) == pytest.approx(float(gj.oedometric_K0_rowe(P["M"])), abs=1e-3)
    with pytest.raises(ValueError, match=r"x_break = 0.2 must be in \[1/\(1\+M\), 1\)"):
        gj.simulate(law, dict(law.default_params(), x_break=0.2), gj.program(gj.oedometric(1.0, "sig1 >= 500")),
                    gj.initial_state(p=100.0, e=0.8))
    # beta_hi = 1 is Rowe everywhere
    P1 = dict(law.default_params(), beta_hi=1.0)
    for r in (1.0, 1.5, 2.5, 4.0):
        s = jnp.array([r * 100.0, 100.0, 100.0])
        assert float(law.nu_law.nu(P1, s)) == pytest.approx(float(gj.Rowe().nu(P1, s)), rel=1e-14)


def test_remark4_and_5_axisymmetric_tests_see_alpha_minus_nu_dprime():
    """Remark 4: with alpha - nu'' = 1 - nu, the undrained path has dp = 0 iff nu' = nu.
    Remark 5: axisymmetric tests see alpha - nu'' only, so alpha = 1 loses nothing."""
    from granjax.paper._runs import alpha_one_difference

    law = gj.EvesqueAnisotropic(stiffness=gj.PowerStiffness())
    st = gj.undrained(1e-3, "eps1 >= 1")
    sigma = jnp.array([180.0, 100.0, 100.0])
    base = law.default_params()
    nu = float(law.nu(base, sigma))
    for d, vertical in ((0.0, True), (0.05, False), (-0.05, False)):
        P = dict(base, alpha=1.0, nu_dprime=nu, nu_prime=nu + d)
        dsig, _, _, _ = gj.response(law, P, st, sigma, 1.75)
        dp, dq = float(jnp.mean(dsig)), float(dsig[0] - dsig[2])
        assert (abs(dp) < 1e-12 * abs(dq)) == vertical
    assert alpha_one_difference(gj.EvesqueIsotropic().default_params()) < 1e-12


def test_branch_dissipation_past_the_singular_point(undrained_dense):
    """The paper argues the characteristic branch dissipates less than continuing at
    dp = 0. With eps_v = 0 both branches strain alike (deps = (1, -1/2, -1/2) deps1), so
    the work rate is q deps1 on both, and the characteristic branch, where q rises with p,
    takes more, for every sample here and every interval (not reproduced: granjax
    follows the paper's rule, and says so in claims.json)."""
    from granjax.paper._runs import branch_dissipation

    _, out = undrained_dense
    char, through = (out[b][1].columns() for b in ("characteristic", "through"))  # e0 = 0.70, p0 = 100
    for d in (0.001, 0.002, 0.01):
        en = branch_dissipation(char, through, d_eps1=d)
        assert en["difference"] == pytest.approx(en["q_difference"], rel=1e-9)
        assert en["work_characteristic"] > en["work_through"] > 0
    # and Rowe's dissipation D = M s3 (1 + K) deps1 (K = 0): s3 rises on the line, falls at dp = 0
    k = int(np.argmax(char["branch"] == 1))
    later = char["eps1"][k] + 0.005
    s3_char = np.interp(later, char["eps1"], char["sig3"])
    s3_through = np.interp(later, through["eps1"], through["sig3"])
    assert s3_char > char["sig3"][k] > s3_through
