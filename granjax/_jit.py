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

:func:`leaf_jit`, and :func:`filter_jit` (``eqx.filter_jit`` for the library's other
top-level programs), compile with :func:`granjax._xla.compiler_options` where they are
called from outside any trace: the command line's XLA settings, per program, where the
process's ``XLA_FLAGS`` does not set them.
"""

from __future__ import annotations

import functools
import threading
from collections import OrderedDict

import equinox as eqx
import jax
import numpy as np

from ._xla import compiler_options, one_run_options

from ._private import trace_state_clean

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
    # (jnp.asarray of a Python number is weakly typed, which jax.jit would key apart)
    if isinstance(a, (int, float)):
        return np.float64(a)
    if getattr(a, "weak_type", False):
        return jax.lax.convert_element_type(a, a.dtype)
    return a


class _Flat:
    """One argument, flattened: its pytree structure, which leaves are inputs, its static
    leaves and its inputs."""

    __slots__ = ("treedef", "where", "static", "inputs")

    def __init__(self, arg, numbers):
        leaves, self.treedef = jax.tree_util.tree_flatten(arg)
        self.where = tuple(_is_input(a, numbers=numbers) for a in leaves)
        self.static = tuple(a for a, w in zip(leaves, self.where) if not w)
        self.inputs = [_as_input(a) for a, w in zip(leaves, self.where) if w]


def _holds_no_tracer(flat: _Flat) -> bool:
    return not any(isinstance(a, jax.core.Tracer) for a in flat.inputs)


def _frozen_flattener(numbers):
    """:class:`_Flat` of an immutable argument, kept per object (:func:`per_instance`)
    with its inputs on the device; an argument holding a tracer (a program traced under
    ``vmap``) is flattened afresh and never kept."""

    def flatten(arg):
        flat = _Flat(arg, numbers)
        if _holds_no_tracer(flat):
            flat.inputs = [jax.device_put(a) for a in flat.inputs]
        return flat

    return per_instance(flatten, keep=_holds_no_tracer)


def leaf_jit(fn, static_numbers=(), frozen=()):
    """``jax.jit(fn)`` over arbitrary pytrees: arrays and Python numbers (as float64) are
    traced inputs; every other leaf, with the pytree structure (an ``eqx.Module``'s
    static fields included), keys the compilation and is passed through unchanged. A
    new value never recompiles; a new structure or a new static leaf does.

    ``static_numbers``: the positions of arguments whose Python numbers stay static
    (the law: its configuration, where a number may set a shape, as under
    ``eqx.filter_jit``).

    ``frozen``: the positions of arguments that are immutable objects (``eqx.Module``
    instances: a law, a program, options). Each object is flattened once, and its inputs
    are put on the device once (kept per object, as :func:`per_instance` keeps). A
    repeated call with the same law, program and options converts only its new values:
    an eager ``simulate`` passes ~25 leaves, and each conversion of a host number costs
    microseconds."""
    compiled: OrderedDict = OrderedDict()
    lock = threading.Lock()
    frozen_flat = {i: _frozen_flattener(i not in static_numbers) for i in frozen}

    def build(treedefs, wheres, statics):
        def flat(*inputs):
            it_in = iter(inputs)
            args = []
            for treedef, where, static in zip(treedefs, wheres, statics):
                it_st = iter(static)
                leaves = [next(it_in) if w else next(it_st) for w in where]
                args.append(jax.tree_util.tree_unflatten(treedef, leaves))
            return fn(*args)

        return _Jit(flat, jax.jit)

    @functools.wraps(fn)
    def call(*args):
        flats = [frozen_flat[i](arg) if i in frozen_flat and hasattr(arg, "__dataclass_fields__")
                 else _Flat(arg, i not in static_numbers) for i, arg in enumerate(args)]
        treedefs = tuple(f.treedef for f in flats)
        wheres = tuple(f.where for f in flats)
        statics = tuple(f.static for f in flats)
        key = (treedefs, wheres, statics)
        with lock:  # callers may share one driver across threads
            jitted = compiled.get(key)
            if jitted is None:
                jitted = compiled[key] = build(treedefs, wheres, statics)
                if len(compiled) > MAX_STRUCTURES:
                    compiled.popitem(last=False)
            else:
                compiled.move_to_end(key)
        return jitted(*(a for f in flats for a in f.inputs))

    return call


def per_instance(method, keep=None):
    """Memoise ``method(self)`` on ``self``'s identity. For immutable objects only (an
    ``eqx.Module`` cannot change after construction); the cache holds its objects, so an
    identity is never reused while cached. Keeps the last :data:`MAX_STRUCTURES`, and
    only the values for which ``keep(value)`` holds (default: all)."""
    memo: OrderedDict = OrderedDict()
    lock = threading.Lock()

    @functools.wraps(method)
    def wrapper(self):
        with lock:
            hit = memo.get(id(self))
        if hit is not None and hit[0] is self:
            return hit[1]
        value = method(self)
        if keep is not None and not keep(value):
            return value
        with lock:
            memo[id(self)] = (self, value)
            if len(memo) > MAX_STRUCTURES:
                memo.popitem(last=False)
        return value

    return wrapper


def _top_level() -> bool:
    """No trace is active: an eager call from the caller's own code, the one place where
    ``jax.jit`` takes compiler options (a jit traced inside another one, or inside
    ``jax.grad``'s linearisation, raises on them). A JAX without the check: never."""
    return trace_state_clean()


class _Jit:
    """``make(fn)`` (``jax.jit``, ``eqx.filter_jit``) with the compile options of where it
    is called, each made at its first use: :func:`~granjax._xla.compiler_options` for a
    call made outside any trace, plain inside one (the caller's trace compiles it, with
    its own options). :meth:`once`: outside a trace, also with
    :func:`~granjax._xla.one_run_options`, for a program that runs once; where those are
    none, the same compiled program as a call's."""

    __slots__ = ("fn", "make", "made", "top", "lock")

    def __init__(self, fn, make):
        self.fn, self.make, self.made, self.top, self.lock = fn, make, {}, None, threading.Lock()

    def _with(self, options: dict):
        """The function made with ``options``: one per set of options, shared by the
        threads that call it (each made function keeps its own traces)."""
        key = tuple(sorted(options.items()))
        jitted = self.made.get(key)
        if jitted is None:
            with self.lock:
                jitted = self.made.get(key)
                if jitted is None:
                    jitted = self.made[key] = (self.make(self.fn, compiler_options=options) if options
                                               else self.make(self.fn))
        return jitted

    def __call__(self, *args, **kwargs):
        if not _top_level():
            return self._with({})(*args, **kwargs)
        if self.top is None:
            self.top = self._with(compiler_options())
        return self.top(*args, **kwargs)

    def once(self, *args, **kwargs):
        """The call, compiled for one run where it is made outside any trace (the options
        read at each call: a process that turns ``jax_disable_most_optimizations`` on or
        off gets the program that setting asks for)."""
        if not _top_level():
            return self._with({})(*args, **kwargs)
        return self._with(dict(compiler_options(), **one_run_options()))(*args, **kwargs)


def filter_jit(fn):
    """``eqx.filter_jit(fn)``, with :func:`~granjax._xla.compiler_options` where
    it is called outside any trace (:class:`_Jit`); a plain function, so that it binds as
    a method too. Its ``once`` attribute is the same call compiled for one run
    (:meth:`_Jit.once`)."""
    jitted = _Jit(fn, eqx.filter_jit)

    @functools.wraps(fn)
    def call(*args, **kwargs):
        return jitted(*args, **kwargs)

    call.once = jitted.once
    return call
