"""Hvorslev-Roscoe (paper p. 6): the planes trajectories arrive in at one critical state."""

import jax.numpy as jnp
import numpy as np
import pytest

import granjax as gj
from granjax.paper._hvorslev import drained_arrival_rowe, hvorslev_roscoe, incremental_plane
from granjax.laws._stiffness import critical_specific_volume


@pytest.fixture(scope="module")
def law():
    return gj.EvesqueIsotropic()


@pytest.fixture(scope="module")
def hr(law):
    return hvorslev_roscoe(law, law.default_params())[0]


def _closed_form_normal(law, P, sigma, v, scale):
    """Isotropic law: deps_v = 3 (1 - 2 nu) dp / E, so the plane is
    3 v scale (1 - 2 nu) dP + E dv = 0 in (P, Q, v) = (p/scale, q/scale, v)."""
    s = jnp.asarray(sigma)
    nu = float(law.nu(P, s))
    E = float(law.stiffness.stiffness(P, s, v))
    n = np.array([3.0 * v * scale * (1.0 - 2.0 * nu), 0.0, E])
    return n / np.linalg.norm(n) * np.sign(E)


@pytest.mark.parametrize("sigma, v", [([300.0, 100.0, 100.0], 1.75), ([180.0, 100.0, 100.0], 1.95),
                                      ([420.0, 150.0, 150.0], 1.86), ([400.0, 250.0, 95.0], 1.87),
                                      ([250.0, 160.0, 120.0], 1.70)])
def test_incremental_plane_closed_form(law, sigma, v):
    """The plane from the zone algebra (SVD of the admissible increments' image) is the
    isotropic law's closed form, with two increments and with three; three independent
    increments still give a plane here (rank 2: the volume follows dp alone)."""
    P = law.default_params()
    expected = _closed_form_normal(law, P, sigma, v, 250.0)
    if sigma[1] == sigma[2]:
        n2, sv2 = incremental_plane(law, P, sigma, v, scale=250.0)
        np.testing.assert_allclose(n2, expected, atol=1e-10)
        assert sv2[1] > 1e-6
    n3, sv3 = incremental_plane(law, P, sigma, v, scale=250.0, axisymmetric=False)
    np.testing.assert_allclose(n3, expected, atol=1e-10)
    assert sv3[2] < 1e-12 * sv3[0]


def test_plane_of_the_singular_zone_at_the_critical_state(law):
    """At the critical state E = 0 and nu = 1/2: N(1/2) dsig = 0 allows every isotropic
    stress increment and every strain increment, so the plane is dq = 0."""
    P = law.default_params()
    s3 = 150.0
    v_cs = float(critical_specific_volume(P, s3 * (3 + P["M"]) / 3))
    n, _ = incremental_plane(law, P, [s3 * (1 + P["M"]), s3, s3], v_cs, scale=250.0)
    np.testing.assert_allclose(np.abs(n), [0.0, 1.0, 0.0], atol=1e-12)


def test_anisotropic_law_with_three_increments_fills_every_direction():
    """With nu' != nu the volume change depends on the Lode direction: at a true-triaxial
    state three independent increments span all of (dp, dq, dv), no plane at all, while on
    the compression axis they still span a plane."""
    law = gj.EvesqueAnisotropic()
    P = law.default_params()
    _, sv_axis = incremental_plane(law, P, [400.0, 160.0, 160.0], 1.87, scale=250.0, axisymmetric=False)
    _, sv_true = incremental_plane(law, P, [400.0, 280.0, 160.0], 1.87, scale=250.0, axisymmetric=False)
    assert sv_axis[2] < 1e-12 * sv_axis[0]
    assert sv_true[2] > 1e-3 * sv_true[0]


def test_dense_drained_paths_arrive_along_the_slow_eigenvector(law, hr):
    """Every dense drained path at s3 arrives along the slow eigenvector of the drained
    flow linearised at the critical state (closed form), and the incremental plane's limit
    along it is dv = S dp/p_cs with that same slope S."""
    d_closed, slope = drained_arrival_rowe(law.default_params(), hr["critical_state"]["s3"])
    dense = [p for p in hr["paths"] if p["kind"] == "drained" and p["side"] == "dense"]
    assert len(dense) == 2 and all(p["reaches"] for p in dense)
    for p in dense:
        np.testing.assert_allclose(p["arrival"], d_closed, atol=3e-3)
        n = np.array(p["plane_limit"])
        assert -n[0] / n[2] == pytest.approx(slope, rel=1e-2)
    assert slope < -0.1  # the drained arrival changes volume: not in the plane dv = 0


def test_arrivals_at_one_critical_state_are_not_coplanar(hr):
    """Undrained (along q = M'' p) and constant-p arrivals keep dv = 0, the drained arrival
    does not: the three directions span space (det = closed form, far from 0), and the
    incremental plane's limit differs by path."""
    assert hr["arrival_triple_product"] == pytest.approx(hr["arrival_triple_product_closed_form"], abs=2e-3)
    assert abs(hr["arrival_triple_product"]) > 0.1
    limits = {p["kind"]: np.array(p["plane_limit"]) for p in hr["paths"] if p.get("plane_limit")}
    np.testing.assert_allclose(limits["undrained"], [0.0, 0.0, 1.0], atol=1e-9)  # nu = 1/2 on the line
    und = next(p for p in hr["paths"] if p["kind"] == "undrained" and p["reaches"])
    np.testing.assert_allclose(und["arrival"], np.array([1.0, 1.2, 0.0]) / np.hypot(1.0, 1.2), atol=1e-9)
    assert np.degrees(np.arccos(abs(limits["drained"] @ limits["undrained"]))) > 30.0
    assert abs(limits["constant_p"][0]) > 1e-3


def test_loose_paths_stop_on_the_characteristic_line(hr):
    """Loose drained and undrained paths stop on q = M'' p above the critical state line:
    Rowe's nu ends contraction at s1/s3 = 1 + M whatever the density."""
    loose = [p for p in hr["paths"] if p["side"] == "loose"]
    assert {p["kind"] for p in loose} == {"drained", "undrained"}
    for p in loose:
        assert not p["reaches"] and p["psi_end"] > 0.01
        assert p["eta_end"] == pytest.approx(1.2, abs=1e-3)


def test_true_triaxial_planes_depend_on_b(hr):
    """At one (p, q, v) the plane and the critical ratio change with the Lode parameter b."""
    tt = hr["true_triaxial"]
    slopes = [t["slope_pcs_dv_dp"] for t in tt]
    assert abs(slopes[-1] / slopes[0] - 1.0) > 0.2
    M = 2.0
    for t in tt:
        b = t["b"]
        assert t["eta_critical"] == pytest.approx(3 * M * np.sqrt(1 - b + b * b) / (3 + M * (1 + b)), rel=1e-12)
