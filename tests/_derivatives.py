"""Forward-mode Jacobians checked against central differences, from one compiled program.

A test that compares ``jax.jacfwd(f)`` with central differences of ``f`` would compile
two driver programs: ``f`` itself and its Jacobian, each seconds of XLA's time. The
Jacobian's program computes ``f`` anyway (forward mode carries the value along), so
:func:`value_and_jacfwd` returns both from one program, and the differences evaluate
``f`` through it: the values are the same function's, run the same way.
"""

import jax
import jax.numpy as jnp
import numpy as np


def value_and_jacfwd(f):
    """``x -> (f(x), jax.jacfwd(f)(x))``, one jitted program (the value rides along as
    the Jacobian's ``aux``)."""

    def with_value(x):
        y = f(x)
        return y, y

    jac = jax.jit(jax.jacfwd(with_value, has_aux=True))

    def call(x):
        J, y = jac(jnp.asarray(x))
        return y, J

    return call


def central_differences(value, x, h):
    """The columns ``(value(x + h_i e_i) - value(x - h_i e_i)) / (2 h_i)``; ``h`` a step
    per entry of ``x``, or one for all."""
    x = jnp.asarray(x)
    h = np.broadcast_to(np.asarray(h, dtype=float), x.shape)
    cols = [(np.asarray(value(x.at[i].add(h[i]))) - np.asarray(value(x.at[i].add(-h[i])))) / (2 * h[i])
            for i in range(x.shape[0])]
    return np.stack(cols, axis=-1)
