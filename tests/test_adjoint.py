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


def test_auto_equals_forward_mode_for_a_few_inputs_and_for_many():
    """Three perturbed scalars (forward mode inside the rule) and all ten parameters plus
    the void ratio (over the forward-mode limit: diffrax's reverse mode inside) give the
    forward-mode Jacobian of the loss to round-off, and central differences in M."""
    few = {k: BASE[k] for k in ("M", "E_ref", "k_p")}
    rest = {k: v for k, v in BASE.items() if k not in few}
    assert len(few) <= _adjoint.FORWARD_MODE_MAX_INPUTS < len(BASE) + 1

    def f(free, adjoint):
        return _loss(dict(rest, **free), 0.72, adjoint)

    g_auto = jax.grad(f)(few, "auto")
    g_fwd = jax.jacfwd(f)(few, "forward")
    for k in few:
        np.testing.assert_allclose(g_auto[k], g_fwd[k], rtol=1e-9, err_msg=k)
    h = 1e-5 * BASE["M"]
    fd = (f(dict(few, M=BASE["M"] + h), "auto") - f(dict(few, M=BASE["M"] - h), "auto")) / (2 * h)
    np.testing.assert_allclose(g_auto["M"], fd, rtol=1e-5)

    many = jax.grad(lambda p, e: _loss(p, e, "auto"), argnums=(0, 1))(BASE, 0.72)
    many_fwd = jax.jacfwd(lambda p, e: _loss(p, e, "forward"), argnums=(0, 1))(BASE, 0.72)
    for k in BASE:
        np.testing.assert_allclose(many[0][k], many_fwd[0][k], rtol=1e-8, atol=1e-14, err_msg=k)
    np.testing.assert_allclose(many[1], many_fwd[1], rtol=1e-8)


def test_auto_under_vmap_and_value_and_grad():
    """Per-sample gradients (vmap over grad) through the rule equal the one-at-a-time ones."""
    Ms = jnp.array([1.6, 2.0, 2.4])

    def f(M):
        return _loss(dict(BASE, M=M), 0.72, "auto")

    vals, grads = jax.vmap(jax.value_and_grad(f))(Ms)
    for M, v, g in zip(Ms, vals, grads):
        v1, g1 = jax.value_and_grad(f)(M)
        np.testing.assert_allclose([v, g], [v1, g1], rtol=1e-10)
