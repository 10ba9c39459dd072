"""``Options(adjoint="auto")`` (the default): ``jax.grad`` in forward mode for a few
perturbed scalars, in diffrax's reverse mode for more; both the exact derivative of the
same discrete solution (granjax/driver/_adjoint.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import granjax as gj
from granjax.driver import _adjoint

LAW = gj.EvesqueIsotropic()
BASE = LAW.default_params()
PROG = gj.program(gj.isotropic(2.0, "p >= 150"), gj.drained_triaxial(1e-3, "eps1 >= 0.03"))
TIGHT = dict(rtol=1e-10, atol=1e-10)


def _loss(params, e0, adjoint):
    tr = gj.simulate(LAW, params, PROG, gj.initial_state(p=100.0, e=e0), gj.Options(adjoint=adjoint, **TIGHT))
    return jnp.sum(jnp.where(tr.valid, tr.q, 0.0) ** 2) * 1e-6 + tr.final("epsv") * 1e3


def test_default_adjoint_is_auto():
    assert gj.Options().adjoint == "auto"
    with pytest.raises(ValueError, match="'auto', 'reverse', 'forward'"):
        gj.Options(adjoint="backwards")


def _central(f, theta, k, rel=1e-5):
    h = rel * max(abs(float(theta[k])), 1e-3)
    return (f(dict(theta, **{k: theta[k] + h})) - f(dict(theta, **{k: theta[k] - h}))) / (2 * h)


def _elasticities_agree(g, fd, theta, f0):
    """``g_k theta_k`` against central differences: 1e-5 relative, plus a floor for the
    entries that vanish (a parameter of unloading on a monotonic path)."""
    got = np.array([float(g[k]) * theta[k] for k in theta])
    ref = np.array([float(fd[k]) * theta[k] for k in theta])
    tol = 1e-5 * np.abs(ref) + 1e-7 * (abs(float(f0)) + np.abs(ref).max())
    assert np.all(np.abs(got - ref) <= tol), dict(zip(theta, np.abs(got - ref) / tol))


def test_auto_matches_central_differences_for_a_few_inputs_and_for_many():
    """Three perturbed scalars (forward mode inside the rule) and all ten parameters plus
    the void ratio (over the forward-mode limit: diffrax's reverse mode inside) give the
    solution's derivative: central differences, entry by entry (forward runs only)."""
    few = {k: BASE[k] for k in ("M", "E_ref", "k_p")}
    rest = {k: v for k, v in BASE.items() if k not in few}
    assert len(few) <= _adjoint.FORWARD_MODE_MAX_INPUTS < len(BASE) + 1

    def f(free):
        return _loss(dict(rest, **free), 0.72, "auto")

    g = jax.grad(f)(few)
    _elasticities_agree(g, {k: _central(f, few, k) for k in few}, few, f(few))

    def f_all(theta):
        return _loss({k: theta[k] for k in BASE}, theta["e0"], "auto")

    theta = dict(BASE, e0=0.72)
    g_all = jax.grad(f_all)(theta)
    _elasticities_agree(g_all, {k: _central(f_all, theta, k) for k in theta}, theta, f_all(theta))


def test_auto_under_vmap_and_value_and_grad():
    """Per-sample gradients (vmap over grad) through the rule equal the one-at-a-time ones."""
    Ms = jnp.array([1.6, 2.0, 2.4])

    def f(M):
        return _loss(dict(BASE, M=M), 0.72, "auto")

    vals, grads = jax.vmap(jax.value_and_grad(f))(Ms)
    for M, v, g in zip(Ms, vals, grads):
        v1, g1 = jax.value_and_grad(f)(M)
        np.testing.assert_allclose([v, g], [v1, g1], rtol=1e-10)


def test_jacfwd_and_jvp_with_the_default_adjoint_run_in_forward_mode():
    """``jax.jacfwd``/``jax.jvp`` of a path with the default options (``"auto"``, a
    custom_vjp JAX cannot push forward) run as ``adjoint="forward"``: the same program,
    so the same numbers bit for bit; other errors are not caught."""
    def q_end(M, adjoint):
        return gj.simulate(LAW, dict(BASE, M=M), PROG, gj.initial_state(p=100.0, e=0.72),
                           gj.Options(adjoint=adjoint, **TIGHT)).final("q")

    auto = jax.jacfwd(lambda M: q_end(M, "auto"))(2.0)
    forward = jax.jacfwd(lambda M: q_end(M, "forward"))(2.0)
    assert np.isfinite(float(auto)) and float(auto) > 0 and np.array_equal(auto, forward)
    (_, t_auto), (_, t_fwd) = (jax.jvp(lambda M, a=a: q_end(M, a), (2.0,), (1.0,)) for a in ("auto", "forward"))
    assert np.array_equal(t_auto, t_fwd)
    # jvp and jacfwd (a vmap of jvp over the basis) are two programs: equal to round-off
    np.testing.assert_allclose(t_auto, auto, rtol=1e-12)
    with pytest.raises(TypeError):  # a user's own error inside a derivative still surfaces
        jax.jacfwd(lambda M: q_end(M, "auto") + "x")(2.0)


def test_hessian_with_the_default_adjoint_matches_differences_of_the_gradient():
    """``jax.hessian`` (forward over reverse) through the default rule: the reverse pass
    is the rule's forward-mode Jacobian, which JAX pushes forward again. Central
    differences of ``jax.jacfwd`` (forward mode) give the same second derivative."""
    def q_end(M, adjoint="auto"):
        return gj.simulate(LAW, dict(BASE, M=M), PROG, gj.initial_state(p=100.0, e=0.72),
                           gj.Options(adjoint=adjoint, **TIGHT)).final("q")

    H = float(jax.hessian(q_end)(2.0))
    d = jax.jacfwd(lambda M: q_end(M, "forward"))
    h = 1e-4
    fd = (float(d(2.0 + h)) - float(d(2.0 - h))) / (2 * h)
    assert np.isfinite(H) and H != 0.0
    assert abs(H - fd) <= 1e-5 * abs(fd), (H, fd)


def test_forward_mode_through_the_default_adjoint_traces_the_driver_once():
    """Under ``jax.jacfwd`` the default rule (a custom_vjp, which JAX runs before it
    refuses to push it forward) is skipped: the forward-mode driver is traced once, not
    the rule's forward pass first and then the driver again."""
    from granjax.driver._simulate import num_traces

    opts = gj.Options(n_save=13, **TIGHT)  # a saving layout no other test uses: a new structure

    def q_end(M):
        return gj.simulate(LAW, dict(BASE, M=M), PROG, gj.initial_state(p=100.0, e=0.72), opts).final("q")

    n0 = num_traces()
    d = jax.jacfwd(q_end)(2.0)
    assert num_traces() == n0 + 1
    forward = jax.jacfwd(lambda M: gj.simulate(LAW, dict(BASE, M=M), PROG, gj.initial_state(p=100.0, e=0.72),
                                               gj.Options(n_save=13, adjoint="forward", **TIGHT)).final("q"))(2.0)
    assert np.array_equal(d, forward) and num_traces() == n0 + 1  # the same program
