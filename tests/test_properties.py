"""Property tests (hypothesis) over random admissible parameters and stress states."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import assume, event, given, settings
from hypothesis import strategies as st

import granjax as gj

LAW = gj.EvesqueIsotropic()
BASE = LAW.default_params()
SETTINGS = settings(max_examples=40, deadline=None)

M_ = st.floats(0.5, 4.0)
S3 = st.floats(5.0, 2000.0)
R = st.floats(1.0, 5.0)
E0 = st.floats(0.55, 1.05)


@SETTINGS
@given(M=M_, s3=S3, e0=E0)
def test_origin_dilatancy_any_state(M, s3, e0):
    params = dict(BASE, M=M)
    _, deps, _, _ = gj.response(LAW, params, gj.drained_triaxial(1e-3, "eps1 >= 1"), jnp.full(3, s3), 1 + e0)
    assert abs(float(deps.sum() / deps[0]) - M / (1 + M)) < 1e-11


@SETTINGS
@given(M=M_, s3=S3, u=st.floats(0.0, 0.999), e0=E0)
def test_drained_dilatancy_is_rowe(M, s3, u, e0):
    """Along s3 = const: K = -depsv/deps1 = r/(1+M) - 1, independent of C0 (while loading:
    the stress ratio is drawn below the peak, r = 1 + u (r_p - 1), so every draw checks)."""
    params = dict(BASE, M=M)
    r_p = float(LAW.stiffness.peak_ratio(params, jnp.full(3, s3), 1 + e0))  # at p = s3: r is set next
    r = 1.0 + u * (r_p - 1.0)
    sigma = jnp.array([r * s3, s3, s3])
    r_p = float(LAW.stiffness.peak_ratio(params, sigma, 1 + e0))  # psi moves with p
    event("below the peak" if r < r_p else "beyond the peak (p moved psi)")
    assume(r < r_p)
    _, deps, zone, _ = gj.response(LAW, params, gj.drained_triaxial(1e-3, "eps1 >= 1"), sigma, 1 + e0)
    assert float(LAW.stiffness.stiffness(params, sigma, 1 + e0)) > 0
    assert int(zone) == 0
    assert abs(float(-deps.sum() / deps[0]) - (r / (1 + M) - 1)) < 1e-9


PRESET_COUNTS = {"solved": 0, "no zone": 0}


@SETTINGS
@given(M=M_, s3=S3, r=R, e0=E0, k=st.floats(-1.0, 3.0))
def _every_preset_solves_its_rows(M, s3, r, e0, k):
    params = dict(BASE, M=M)
    sigma = jnp.array([r * s3, s3, s3])
    for stage in (gj.isotropic(1.0, "p >= 1e9"), gj.drained_triaxial(1e-3, "eps1 >= 1"),
                  gj.constant_p(1e-3, "eps1 >= 1"), gj.undrained(1e-3, "eps1 >= 1"),
                  gj.oedometric(1.0, "sig1 >= 1e9"), gj.proportional(k, 1.0, "p >= 1e9"),
                  gj.true_triaxial(0.3, 1e-3, "eps1 >= 1")):
        dsig, deps, _, n_adm = gj.response(LAW, params, stage, sigma, 1 + e0)
        # a stress-controlled preset beyond the peak has no admissible zone (a documented
        # failure, NO_ZONE): counted, and its rows are not checked
        solved = int(n_adm) > 0
        PRESET_COUNTS["solved" if solved else "no zone"] += 1
        event(f"{stage.name}: {'solved' if solved else 'no zone'}")
        if solved:
            lhs = stage.S @ dsig + stage.E @ deps
            scale = 1.0 + float(jnp.max(jnp.abs(dsig)))
            np.testing.assert_allclose(lhs, stage.b, atol=1e-9 * scale)


def test_every_preset_solves_its_rows():
    PRESET_COUNTS.update(solved=0, **{"no zone": 0})
    _every_preset_solves_its_rows()
    total = sum(PRESET_COUNTS.values())
    assert total >= 7 * 20
    assert PRESET_COUNTS["no zone"] <= 0.25 * total, PRESET_COUNTS  # the rows were checked on most draws


@SETTINGS
@given(M=M_, lo=st.floats(0.3, 3.0), hi=st.floats(0.3, 3.0), x1=st.floats(0.1, 1.0), x2=st.floats(0.1, 1.0))
def test_power_nu_is_monotone_and_half_at_characteristic(M, lo, hi, x1, x2):
    law = gj.PowerNu()
    params = {"M": M, "beta_lo": lo, "beta_hi": hi}
    nu = lambda x: float(law.nu(params, jnp.array([100.0, 100.0 * x, 100.0 * x])))  # noqa: E731
    assert abs(nu(1 / (1 + M)) - 0.5) < 1e-12
    x1, x2 = sorted((x1, x2))  # every draw checks monotonicity
    assert nu(x1) >= nu(x2)


@jax.jit
def _dissipation_values(M, r):
    """The test's values in one compiled program (an eager Newton solve retraces its
    closure at every call: a quarter of a second each)."""
    params = {"M": M}
    sigma = jnp.array([r * 100.0, 100.0, 100.0])
    K = 2 * gj.schofield_wroth().nu(params, sigma) - 1
    s_c = jnp.array([(1 + M) * 100.0, 100.0, 100.0])
    return (gj.rowe_by_dissipation().nu(params, sigma), gj.Rowe().nu(params, sigma), K,
            gj.schofield_wroth_dissipation(params, sigma[0], sigma[2], K), gj.schofield_wroth().nu(params, s_c))


@SETTINGS
@given(M=M_, r=R)
def test_dissipation_laws(M, r):
    nu_d, nu_rowe, K, D, nu_c = (float(a) for a in _dissipation_values(M, r))
    assert abs(nu_d - nu_rowe) < 1e-11
    s1, s3 = r * 100.0, 100.0
    assert abs(s1 - s3 * (1 + K) - D) < 1e-9 * s1
    # same characteristic state r = 1 + M for both
    assert abs(nu_c - 0.5) < 1e-12


@SETTINGS
@given(phi=st.floats(15.0, 45.0))
def test_rowe_phi_round_trip(phi):
    M = gj.rowe_M_from_phi(phi)
    assert abs(float(gj.phi_from_rowe_M(M)) - phi) < 1e-9
    s = np.sin(np.deg2rad(phi))
    assert abs(float(1 + M) - np.tan(np.pi / 4 + np.deg2rad(phi) / 2) ** 2) < 1e-10
    assert abs(float(1 + M) - (1 + s) / (1 - s)) < 1e-10


def test_principal_descending_is_the_sort_by_selects():
    """The selects that replace ``jnp.sort(sigma)[::-1]`` in the unloading zone give its
    values exactly, ties and permutations included, and each entry's tangent is one
    input's (an identity row of the Jacobian where the values are distinct)."""
    import itertools

    import jax

    from granjax._conventions import principal_descending

    rng = np.random.default_rng(3)
    cases = [rng.uniform(-5, 5, 3) for _ in range(50)]
    cases += [np.array(p, dtype=float) for base in ((1.0, 2.0, 3.0), (2.0, 2.0, 1.0), (1.0, 1.0, 3.0), (4.0, 4.0, 4.0))
              for p in itertools.permutations(base)]
    for s in cases:
        s = jnp.asarray(s)
        assert np.array_equal(principal_descending(s), jnp.sort(s)[::-1]), s
    batch = jnp.asarray(np.stack(cases))
    assert np.array_equal(principal_descending(batch), jnp.sort(batch, axis=-1)[:, ::-1])
    for s in cases[:50]:  # distinct values: the Jacobian is the sort's permutation
        J = jax.jacfwd(principal_descending)(jnp.asarray(s))
        assert np.array_equal(J, np.eye(3)[np.argsort(-s)])
