"""The hyperbolic stiffness option: closed forms, its limits, the properties it
keeps, and gradients in its parameters against central differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import granjax as gj
from granjax.paper._runs import oedometric_K0
from granjax.laws._stiffness import signed_power

TIGHT = gj.Options(rtol=1e-12, atol=1e-12)
HYP = gj.EvesqueIsotropic(stiffness=gj.HyperbolicStiffness())


def test_duncan_chang_hyperbola_in_closed_form():
    """a_E = 2 with a fixed peak ratio (k_p = 0): at constant s3, dq = E deps1 with
    E = E_i (1 - q/q_f)^2, i.e. Kondner's hyperbola q = eps1 / (1/E_i + eps1/q_f),
    E_i = E_ref (s3/p_ref)^n exp(-k_E (v - Gamma)) and q_f = M s3 (k_E = 0 here: v moves)."""
    params = dict(HYP.default_params(), a_E=2.0, k_p=0.0, k_E=0.0, M=2.3, E_ref=30_000.0, n=0.6)
    s3 = 150.0
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.1"))
    c = gj.check(gj.simulate(HYP, params, prog, gj.initial_state(p=s3, e=0.7), TIGHT), prog).columns()
    E_i = params["E_ref"] * (s3 / params["p_ref"]) ** params["n"]
    q_f = params["M"] * s3
    expected = c["eps1"] / (1.0 / E_i + c["eps1"] / q_f)
    np.testing.assert_allclose(c["q"], expected, rtol=1e-7, atol=1e-6)
    assert c["q"][-1] > 0.9 * q_f  # the path reached the curved part


def test_linear_shape_without_density_term_is_the_density_law():
    """a_E = 1, k_E = 0 is DensityStiffness, at any state (dense, loose past the knee,
    past the peak, extension-mirrored)."""
    dens, hyp = gj.DensityStiffness(), gj.HyperbolicStiffness()
    params = dict(HYP.default_params(), a_E=1.0, k_E=0.0)
    rng = np.random.default_rng(0)
    for _ in range(200):
        s3 = rng.uniform(20.0, 800.0)
        sigma = jnp.array([s3 * rng.uniform(1.0, 6.0), s3 * rng.uniform(0.8, 1.2), s3])
        v = rng.uniform(1.6, 2.1)
        assert float(hyp.stiffness(params, sigma, v)) == pytest.approx(float(dens.stiffness(params, sigma, v)),
                                                                       rel=1e-13, abs=1e-9)
        assert float(hyp.reference(params, sigma, v)) == float(dens.reference(params, sigma, v))


def test_void_ratio_term_scales_the_stiffness_and_the_unloading_zone():
    hyp = gj.HyperbolicStiffness()
    params = dict(HYP.default_params(), k_E=4.0)
    sigma = jnp.array([200.0, 100.0, 100.0])
    ratio = hyp.reference(params, sigma, 1.70) / hyp.reference(params, sigma, 1.80)
    assert float(ratio) == pytest.approx(np.exp(4.0 * 0.10), rel=1e-13)  # denser: stiffer
    # the peak is the density law's: E vanishes at r = r_p whatever a_E and k_E (k_p = 0
    # here, so that r_p = 1 + M does not move with p)
    for a_E in (1.0, 1.5, 3.0):
        p = dict(params, a_E=a_E, k_p=0.0)
        rp = float(hyp.peak_ratio(p, sigma, 1.75))
        assert float(hyp.stiffness(p, jnp.array([rp * 100.0, 100.0, 100.0]), 1.75)) == pytest.approx(0.0, abs=1e-6)


def test_signed_power_is_smooth_at_zero():
    for a in (1.0, 1.4, 2.0):
        g_y, g_a = jax.grad(signed_power, argnums=(0, 1))(0.0, a)
        assert np.isfinite(float(g_y)) and np.isfinite(float(g_a)) and float(g_a) == 0.0
        assert float(g_y) == pytest.approx(1.0 if a == 1.0 else 0.0, abs=1e-12)
        for y in (-0.7, 0.3, 1.0):
            assert float(signed_power(y, a)) == pytest.approx(np.sign(y) * abs(y) ** a, rel=1e-14)


def test_the_stiffness_option_keeps_K0_and_the_characteristic_state():
    """Only C0 changes: the oedometric asymptote is Rowe's (0.5 at M = 2), and along a
    drained path the characteristic state (no volume change, between contraction and
    dilation) is still at s1/s3 = 1 + M, Rowe's law holding at every point."""
    params = dict(HYP.default_params(), a_E=1.6, k_E=5.0, M=2.0)
    assert oedometric_K0(HYP, params) == pytest.approx(float(gj.oedometric_K0_rowe(2.0)), abs=1e-3)
    for e0 in (0.6, 0.75):  # dense: it contracts, then dilates
        c = gj.check(gj.simulate(HYP, params, gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.1")),
                                 gj.initial_state(p=100.0, e=e0), gj.Options(rtol=1e-10, atol=1e-12,
                                                                              n_save=2001))).columns()
        r = c["sig1"] / c["sig3"]
        K = -np.gradient(c["epsv"], c["eps1"])  # the dilatancy, -depsv/deps1
        # Rowe, r = (1 + M)(1 + K), to the differences' accuracy
        assert np.max(np.abs(r[5:-5] / (3.0 * (1.0 + K[5:-5])) - 1.0)) < 2e-3
        i = int(np.flatnonzero((K[:-1] < 0) & (K[1:] >= 0))[0])  # the characteristic state
        at = r[i] + (r[i + 1] - r[i]) * (0.0 - K[i]) / (K[i + 1] - K[i])
        assert at == pytest.approx(3.0, rel=1e-3)


@pytest.mark.slow
def test_jacfwd_in_the_stiffness_parameters_matches_central_differences():
    """Through a dense drained path past its peak (E through zero, softening)."""
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.08"))
    base = HYP.default_params()
    names = ("a_E", "k_E", "E_ref")

    def out(theta, options):
        params = dict(base, **{k: theta[i] for i, k in enumerate(names)})
        tr = gj.simulate(HYP, params, prog, gj.initial_state(p=100.0, e=0.65), options)
        return jnp.stack([tr.final("q"), tr.final("epsv")])

    theta = jnp.array([1.6, 4.0, 30_000.0])
    f0 = out(theta, TIGHT)
    J = jax.jacfwd(lambda th: out(th, gj.Options(adjoint="forward", rtol=1e-12, atol=1e-12)))(theta)
    cols = []
    for i in range(len(names)):
        h = 1e-5 * abs(float(theta[i]))
        cols.append((out(theta.at[i].add(h), TIGHT) - out(theta.at[i].add(-h), TIGHT)) / (2 * h))
    F = np.stack(cols, axis=1)
    scale = np.abs(np.asarray(theta))[None, :]
    tol = 3e-5 * np.abs(F * scale) + 1e-7 * (np.abs(np.asarray(f0))[:, None] + np.abs(F * scale).max(axis=1, keepdims=True))
    assert np.all(np.abs((np.asarray(J) - F) * scale) <= tol)
    # the path went past its peak: q fell from its maximum
    c = gj.simulate(HYP, dict(base, a_E=1.6, k_E=4.0, E_ref=30_000.0), prog,
                    gj.initial_state(p=100.0, e=0.65), TIGHT).columns()
    assert c["q"].max() > c["q"][-1] * 1.02
