"""Calling the driver from Python at the cost of its compiled program.

An eager :func:`granjax.simulate` call should cost its compiled program, not Python:
``eqx.filter_jit``'s partition of every argument, Python numbers turned into device
arrays one eager op at a time, and a law's parameter table rebuilt at each check would
cost more than a short path itself. This module holds the two cures:

* :func:`leaf_jit`: a jit whose key is the arguments' pytree structure and their
  non-numeric leaves (strings, callables: what changes the program), while arrays **and
  Python numbers** are its inputs. It is what ``eqx.filter_jit`` over arguments passed
  through :func:`granjax._state.as_leaves` computed, in one flatten and one dictionary
  lookup.
* :func:`per_instance`: memoise a method of an immutable object (an ``eqx.Module``) on
  the object's identity (a law's parameter table, a program's structural form).
"""

from __future__ import annotations

import functools
import threading
from collections import OrderedDict

import jax
import numpy as np

#: how many compiled structures one :func:`leaf_jit` keeps (each holds jax's own cache)
MAX_STRUCTURES = 256


def _is_input(a, numbers=True) -> bool:
    """Arrays (jax, NumPy: numeric) and, where ``numbers``, Python numbers are inputs;
    the rest keys the compilation."""
    if isinstance(a, jax.Array):
        return True
    if isinstance(a, (np.ndarray, np.generic)):
        return a.dtype.kind in "biufc"
    return numbers and isinstance(a, (int, float)) and not isinstance(a, bool)


def _as_input(a):
    # a Python number is a float64 scalar, the type granjax._state.as_leaves gives it:
    # 2, 2.0, np.float64(2) and jnp.asarray(2.0) are one input to one compiled program
    return np.float64(a) if isinstance(a, (int, float)) else a


def leaf_jit(fn, static_numbers=()):
    """``jax.jit(fn)`` over arbitrary pytrees: arrays and Python numbers (as float64) are
    traced inputs; every other leaf, with the pytree structure (an ``eqx.Module``'s
    static fields included), keys the compilation and is passed through unchanged. A
    new value never recompiles; a new structure or a new static leaf does.

    ``static_numbers``: the positions of arguments whose Python numbers stay static
    (the law: its configuration, where a number may set a shape, as under
    ``eqx.filter_jit``)."""
    compiled: OrderedDict = OrderedDict()
    lock = threading.Lock()

    def build(treedef, where, static):
        def flat(*inputs):
            it_in, it_st = iter(inputs), iter(static)
            leaves = [next(it_in) if w else next(it_st) for w in where]
            return fn(*jax.tree_util.tree_unflatten(treedef, leaves))

        return jax.jit(flat)

    @functools.wraps(fn)
    def call(*args):
        where, leaves = [], []
        for i, arg in enumerate(args):
            arg_leaves = jax.tree_util.tree_leaves(arg)
            where += [_is_input(a, numbers=i not in static_numbers) for a in arg_leaves]
            leaves += arg_leaves
        where = tuple(where)
        treedef = jax.tree_util.tree_structure(args)
        static = tuple(a for a, w in zip(leaves, where) if not w)
        key = (treedef, where, static)
        with lock:  # callers may share one driver across threads
            jitted = compiled.get(key)
            if jitted is None:
                jitted = compiled[key] = build(treedef, where, static)
                if len(compiled) > MAX_STRUCTURES:
                    compiled.popitem(last=False)
            else:
                compiled.move_to_end(key)
        return jitted(*(_as_input(a) for a, w in zip(leaves, where) if w))

    return call


def per_instance(method):
    """Memoise ``method(self)`` on ``self``'s identity. For immutable objects only (an
    ``eqx.Module`` cannot change after construction); the cache holds its objects, so an
    identity is never reused while cached. Keeps the last :data:`MAX_STRUCTURES`."""
    memo: OrderedDict = OrderedDict()
    lock = threading.Lock()

    @functools.wraps(method)
    def wrapper(self):
        with lock:
            hit = memo.get(id(self))
        if hit is not None and hit[0] is self:
            return hit[1]
        value = method(self)
        with lock:
            memo[id(self)] = (self, value)
            if len(memo) > MAX_STRUCTURES:
                memo.popitem(last=False)
        return value

    return wrapper
