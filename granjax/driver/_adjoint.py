"""``Options(adjoint="auto")``: a reverse-mode derivative computed the cheaper way.

``jax.grad`` of a loss through :func:`granjax.simulate` needs a vector-Jacobian product of
the trajectory. diffrax's ``RecursiveCheckpointAdjoint`` computes it in reverse mode: a
program about twice the size of the forward-mode Jacobian's (the undrained path: 43 000
HLO operations against 21 000, 16 + 25 s to trace and compile against 8 + 10 s) that runs
about six forward runs long. When only a few scalars are differentiated (a user's loss
over ``M``, or over a law's handful of parameters), pushing them forward is cheaper in
both: ``jax.custom_vjp`` with ``symbolic_zeros`` tells this rule which inputs are
perturbed; with at most :data:`FORWARD_MODE_MAX_INPUTS` perturbed scalars the forward
pass computes the trajectory and its Jacobian in those inputs (diffrax ``ForwardMode``,
one ``jvp`` per input), and the backward pass is a contraction with it. With more (a
neural ν-law's weights), it is diffrax's reverse mode, as ``adjoint="reverse"``.

Both give the exact derivative of the same discrete solution, so ``"auto"`` equals
``"reverse"`` to round-off (6e-14 relative on the undrained loss of
benchmarks/programs.py; tests/test_adjoint.py checks both branches against central
differences). JAX cannot push a ``custom_vjp`` forward, so under ``jax.jvp`` /
``jax.jacfwd`` :func:`granjax.simulate` runs ``"auto"`` as ``"forward"`` (the rule's own
choice for a few inputs, and the same program).

The rule sits outside the driver's jits: its primal calls the jitted driver, and its
forward pass the jitted program of the forward-mode Jacobian (:func:`jacobian_of`, keyed
on which inputs are perturbed). Under an eager ``jax.grad`` each of them is then a call
from outside any trace, compiled as one program with granjax's XLA settings
(:mod:`granjax._xla`); inside a trace of the caller's they are nested jits, as before.
A call with no traced input (nothing can differentiate it) skips the rule and runs the
forward-mode driver directly.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import CustomVJPPrimal, SymbolicZero

#: the most perturbed scalars for which ``adjoint="auto"`` differentiates in forward mode
#: (each costs one tangent of the forward run; the reverse mode costs about six forward
#: runs, whatever their number)
FORWARD_MODE_MAX_INPUTS = 8


class _Slot:
    """Where a perturbed input sits in the arguments of the Jacobian's program: a static
    leaf (it keys the compilation), replaced inside by the input it stands for."""

    __slots__ = ("index",)

    def __init__(self, index: int):
        self.index = index

    def __eq__(self, other):
        return isinstance(other, _Slot) and other.index == self.index

    def __hash__(self):
        return hash((_Slot, self.index))


def _inexact_leaves(tree) -> list:
    """The leaves of ``tree`` a derivative reaches (floating point), in order."""
    return [a for a in jax.tree_util.tree_leaves(tree) if jnp.issubdtype(a.dtype, jnp.inexact)]


def _is_slot(a) -> bool:
    return isinstance(a, _Slot)


def jacobian_of(solve):
    """``(trajectory, jacobian)`` of ``solve`` (the driver, unjitted) in the inputs its
    arguments mark with :class:`_Slot`, in forward mode: one ``jvp`` for a single scalar,
    ``jax.jacfwd`` otherwise. ``jacobian[m][k]``: d(differentiable output m)/d(input k),
    shaped output + input."""
    def jacobian(law, params, program, state0, options, xs):
        tree = (law, params, program, state0, options)

        def of(xs_):
            args = jax.tree_util.tree_map(lambda a: xs_[a.index] if _is_slot(a) else a, tree, is_leaf=_is_slot)
            out = solve(*args[:4], dataclasses.replace(args[4], adjoint="forward"))
            return _inexact_leaves(out), out

        if len(xs) == 1 and np.size(xs[0]) == 1:  # one scalar: one jvp (jacfwd would vmap it)
            x = xs[0]
            (_, out), (tangents, _) = jax.jvp(lambda x_: of([x_]), (x,), (jnp.ones_like(x),))
            return out, [(jnp.reshape(t, jnp.shape(t) + jnp.shape(x)),) for t in tangents]
        jac, out = jax.jacfwd(of, has_aux=True)(xs)
        return out, jac

    return jacobian


def auto_adjoint(solve, args, options, jacobian):
    """``solve(*args, options)`` under the ``"auto"`` reverse-mode rule.

    ``solve`` is the jitted driver (:func:`granjax.simulate`'s program) and ``jacobian``
    the jitted program of :func:`jacobian_of`; ``args`` are the driver's inputs before
    the options. The rule sits outside both jits, so that under an eager ``jax.grad``
    each of them is a call from outside any trace, compiled with granjax's XLA settings
    (:mod:`granjax._xla`), and inside a trace of the caller's both are plain nested jits.
    The arrays of ``args`` and ``options`` are the rule's inputs; the rest (static
    fields, names) is closed over, and so is what the forward pass learns about the
    structure (``custom_vjp`` residuals are arrays only)."""
    dynamic, static = eqx.partition((args, options), eqx.is_array)

    def run(dyn, adjoint):
        args, opts = eqx.combine(dyn, static)
        return solve(*args, dataclasses.replace(opts, adjoint=adjoint))

    # The primal is the forward-mode solve: the same steps and values as the reverse
    # mode's (an adjoint changes only derivatives), without the checkpointed loop.
    @jax.custom_vjp
    def primal(dyn):
        return run(dyn, "forward")

    seen = {}

    def fwd(dyn):
        leaves, in_def = jax.tree_util.tree_flatten(dyn, is_leaf=lambda a: isinstance(a, CustomVJPPrimal))
        values = [leaf.value for leaf in leaves]
        where = [i for i, leaf in enumerate(leaves) if leaf.perturbed and jnp.issubdtype(jnp.result_type(leaf.value), jnp.inexact)]
        xs = [values[i] for i in where]
        forward_mode = sum(int(np.prod(np.shape(x))) for x in xs) <= FORWARD_MODE_MAX_INPUTS
        seen.update(in_def=in_def, n_in=len(leaves), where=where, forward_mode=forward_mode)
        if not where:
            out, residual = run(jax.tree_util.tree_unflatten(in_def, values), "forward"), None  # as the primal
        elif forward_mode:  # the Jacobian in the perturbed inputs, one tangent each
            marked = list(values)
            for k, i in enumerate(where):
                marked[i] = _Slot(k)
            tree_args, opts = eqx.combine(jax.tree_util.tree_unflatten(in_def, marked), static)
            out, residual = jacobian(*tree_args, opts, xs)
        else:
            def of(xs_):
                vals = list(values)
                for i, x in zip(where, xs_):
                    vals[i] = x
                out = run(jax.tree_util.tree_unflatten(in_def, vals), "reverse")
                return _inexact_leaves(out), out

            _, residual, out = jax.vjp(of, xs, has_aux=True)
        out_leaves, out_def = jax.tree_util.tree_flatten(out)
        diff_at = [k for k, a in enumerate(out_leaves) if jnp.issubdtype(a.dtype, jnp.inexact)]
        seen.update(out_def=out_def, diff_at=diff_at, diff_shapes=[jnp.shape(out_leaves[k]) for k in diff_at],
                    diff_dtypes=[out_leaves[k].dtype for k in diff_at])
        return out, residual

    def bwd(residual, ct):
        ct_leaves = jax.tree_util.tree_leaves(ct, is_leaf=_is_zero)
        diff = [ct_leaves[k] for k in seen["diff_at"]]
        if not seen["where"]:
            cts = []
        elif seen["forward_mode"]:
            # residual[m][i]: d(output m)/d(input i), shaped output + input. An output
            # the loss does not read has a symbolic zero here, so its Jacobian is never
            # used, and JAX drops its computation from the forward pass.
            cts = []
            for i in range(len(seen["where"])):
                terms = [jnp.tensordot(c, residual[m][i], axes=c.ndim) for m, c in enumerate(diff) if not _is_zero(c)]
                cts.append(sum(terms[1:], terms[0]) if terms else None)
        else:
            cts = residual([jnp.zeros(shape, dtype) if _is_zero(c) else c
                            for c, shape, dtype in zip(diff, seen["diff_shapes"], seen["diff_dtypes"])])[0]
        out = [None] * seen["n_in"]
        for i, c in zip(seen["where"], cts):
            out[i] = c
        return (jax.tree_util.tree_unflatten(seen["in_def"], out),)

    primal.defvjp(fwd, bwd, symbolic_zeros=True)
    return primal(dynamic)


def _is_zero(c) -> bool:
    return c is None or isinstance(c, SymbolicZero)
