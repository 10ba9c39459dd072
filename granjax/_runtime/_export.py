"""Ahead-of-time driver programs for the command line (``jax.export``).

The persistent compilation cache (:mod:`granjax._runtime._cache`) skips XLA's compilation, not
JAX's tracing: a warm ``granjax simulate`` would still spend seconds tracing diffrax.
:func:`simulate_exported` therefore also keeps the *exported* program (StableHLO, via
``jax.export``) of each program structure on disk, next to the compilation cache; a
later run with the same structure deserializes it and calls it, tracing nothing (its
compilation then comes from the compilation cache). :func:`call_exported` does the same
for any function of granjax's own classes; the command line turns it on
(:func:`enable_exports`) for a fit's residual Jacobian and the batched trajectories of
its scores and report. A program with a host callback cannot be exported and runs the
ordinary way; the command line traces none (equinox's checks as NaN,
:mod:`granjax._runtime._checks`), and the mode its checks were traced with is part of the key.

The key is everything static: the law (its class and configuration), the structural
program (:meth:`granjax.Program.structural`), the static options, the shapes and dtypes
of every leaf, the jax/jaxlib versions and a hash of granjax's own source, so an edited
granjax never runs a stale program. Only laws made of granjax's own classes are
exported (a user law's code is not in the key); any other runs through
:func:`granjax.simulate` as usual. Same results either way: the exported program is the
same function.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import re
import threading
from collections import OrderedDict
from pathlib import Path

import equinox as eqx
import jax
import numpy as np

from ._checks import mode as checks_mode
from .._jit import _Jit
from .._xla import one_run_options
from ..driver import Options, Trajectory, integrate, prepare
from .._state import as_leaves


@functools.lru_cache(maxsize=1)
def _source_hash() -> str:
    h = hashlib.sha256()
    root = Path(__file__).resolve().parents[1]  # the granjax package, every subpackage
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _own_classes_only(obj) -> bool:
    """True when ``obj`` and every module inside it are granjax's own classes."""
    if isinstance(obj, eqx.Module):
        if not type(obj).__module__.startswith("granjax."):
            return False
        return all(_own_classes_only(getattr(obj, f.name)) for f in dataclasses.fields(obj))
    if isinstance(obj, (tuple, list)):
        return all(_own_classes_only(o) for o in obj)
    if isinstance(obj, dict):
        return all(_own_classes_only(o) for o in obj.values())
    return not callable(obj) or isinstance(obj, (jax.Array,))


#: The LAPACK custom calls the driver's programs contain (lineax's QR in the event root
#: finder, the determinant of the phase reduction).
_LAPACK = ("lapack_dgeqrf_ffi", "lapack_dorgqr_ffi", "lapack_dormqr_ffi", "lapack_dgetrf_ffi",
           "lapack_dtrsm_ffi", "lapack_dpotrf_ffi", "lapack_dgesdd_ffi")


def _checks(targets):
    return [jax.export.DisabledSafetyCheck.custom_call(t) for t in sorted(targets)]


def _key(static, treedef, leaves) -> str:
    import jaxlib

    parts = [repr(jax.tree_util.tree_flatten(static)), repr(treedef),
             repr([(tuple(x.shape), str(x.dtype)) for x in leaves]),
             jax.__version__, jaxlib.__version__, _source_hash(), checks_mode()]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:32]


#: The programs :func:`call_exported` read or wrote in this process, by file: a program
#: called again (every iteration of a fit) is neither read nor compiled again.
_LOADED: OrderedDict = OrderedDict()
_MAX_LOADED = 64
_LOCK = threading.Lock()

#: The folder :func:`call_exported` keeps programs in, once :func:`enable_exports` is
#: called (the command line does; the library by itself writes nothing).
_EXPORTS: list = []


def enable_exports(folder=None) -> Path | None:
    """Let :func:`call_exported` keep exported programs in ``folder`` (default: the
    compilation cache's folder; ``None`` when that is disabled)."""
    from ._cache import cache_dir

    folder = cache_dir() if folder is None else Path(folder)
    _EXPORTS[:] = [] if folder is None else [folder]
    return folder


def _uncommitted(x):
    """An input as an uncommitted array. An exported program's outputs are committed to
    their device, and JAX compiles a committed and an uncommitted input separately: a
    fit's second Jacobian (its ``theta`` computed from the first's outputs) would compile
    the program again."""
    if isinstance(x, jax.Array) and x.committed and len(x.devices()) == 1:
        return np.asarray(x)
    return x


def call_exported(name, fn, args, unflatten=None, folder=None, once=False):
    """``fn(*args)`` from the exported program of its structure, kept in ``folder``
    (default: the one :func:`enable_exports` set; none: a plain call). Arrays in ``args``
    are the program's inputs; everything else keys it (see the module's docstring).
    ``fn``'s output must be made of tuples, lists and dicts of arrays, or ``unflatten``
    must rebuild it from its list of leaves. ``once``: a program that runs once, compiled
    so (:func:`granjax._xla.one_run_options`; ``fn`` is then a :func:`granjax._jit.filter_jit`
    function, whose ``once`` is called where there is no exported program)."""
    got = _exported(name, fn, args, unflatten, folder)
    if got is None:  # exports off, or a program jax.export cannot hold: the ordinary way
        return fn.once(*args) if once else fn(*args)
    exported, leaves = got
    out = _caller(exported).once(*leaves) if once and one_run_options() else exported.call(*leaves)
    return out if unflatten is None else unflatten(list(out))


#: Each exported program's call under :class:`granjax._jit._Jit`, for a call compiled for
#: one run (its ``jax.jit`` kept, so that its in-memory cache serves a later call)
_CALLERS: OrderedDict = OrderedDict()


def _caller(exported) -> _Jit:
    with _LOCK:
        hit = _CALLERS.get(id(exported))
        if hit is None or hit[0] is not exported:
            hit = _CALLERS[id(exported)] = (exported, _Jit(exported.call, jax.jit))
            if len(_CALLERS) > _MAX_LOADED:
                _CALLERS.popitem(last=False)
    return hit[1]


def prepare_exported(name, fn, args, unflatten=None, folder=None) -> bool:
    """Read or export (trace and lower) the program :func:`call_exported` would call with
    the same arguments, without compiling or running it; whether there is one. A caller
    that wants other work to start once its own program is traced (that work's tracing
    would otherwise take turns with this one's, under Python's lock) calls this first."""
    return _exported(name, fn, args, unflatten, folder) is not None


def _exported(name, fn, args, unflatten, folder):
    """``(exported program, its input leaves)`` for ``fn(*args)``, or ``None``."""
    folder = (_EXPORTS[0] if _EXPORTS else None) if folder is None else Path(folder)
    if folder is None or not _own_classes_only(args):
        return None
    dyn, static = eqx.partition(args, eqx.is_array)
    leaves, treedef = jax.tree_util.tree_flatten(dyn)
    leaves = [_uncommitted(x) for x in leaves]
    path = Path(folder) / f"export-{name}-{_key(static, treedef, leaves)}.bin"
    with _LOCK:
        exported = _LOADED.get(path)
    if exported is None:
        exported = _read(path) or _export(path, fn, static, treedef, leaves, unflatten)
        if exported is None:
            return None
        with _LOCK:  # one object per entry: jax's in-memory cache then serves every later call
            _LOADED[path] = exported
            if len(_LOADED) > _MAX_LOADED:
                _LOADED.popitem(last=False)
    return exported, leaves


def _read(path):
    """The exported program in ``path``; ``None`` if there is none, or a damaged or
    foreign one (it is then exported afresh)."""
    if not path.exists():
        return None
    try:
        return jax.export.deserialize(bytearray(path.read_bytes()))
    except Exception:
        return None


def _export(path, fn, static, treedef, leaves, unflatten):
    """Export ``fn`` at ``leaves``' shapes and write it to ``path``; ``None`` where
    ``jax.export`` cannot hold the program (a host callback, say)."""
    def flat(*xs):
        out = fn(*eqx.combine(jax.tree_util.tree_unflatten(treedef, list(xs)), static))
        return out if unflatten is None else tuple(jax.tree_util.tree_leaves(out))

    specs = [jax.ShapeDtypeStruct(x.shape, x.dtype) for x in leaves]
    jitted = jax.jit(flat)
    # LAPACK custom calls carry no cross-version guarantee; the key pins jax and
    # jaxlib, so the entry is only ever read by the versions that wrote it.
    try:
        try:
            exported = jax.export.export(jitted, disabled_checks=_checks(_LAPACK))(*specs)
        except ValueError:  # another custom call: find them all (one more lowering)
            targets = set(re.findall(r"custom_call @(\w+)", jitted.lower(*specs).as_text()))
            if any("callback" in t for t in targets):  # a host callback does not serialize
                return None
            exported = jax.export.export(jitted, disabled_checks=_checks(targets))(*specs)
    except Exception:
        return None
    blob = exported.serialize()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{id(blob)}")
        tmp.write_bytes(blob)
        tmp.replace(path)  # atomic: a parallel reader sees the whole entry or none
    except OSError:
        pass
    # run what a later process will read: the same module, so the same compilation
    # cache entry (the in-memory export's module need not be byte-identical)
    return jax.export.deserialize(bytearray(blob))


def trajectory_structure(x0):
    """The pytree structure of a :class:`Trajectory` (batched or not) whose internal
    variables have the structure of ``x0`` (any one state's)."""
    like = Trajectory(**{f.name: 0 for f in dataclasses.fields(Trajectory) if f.name != "x"}, x=x0)
    return jax.tree_util.tree_structure(like)


def trajectory_unflatten(x0):
    """Rebuild a :class:`Trajectory` (batched or not) from its leaves (the structure of
    :func:`trajectory_structure`)."""
    structure = trajectory_structure(x0)
    return lambda leaves: jax.tree_util.tree_unflatten(structure, leaves)


def simulate_exported(law, params, program, state0, options: Options | None = None, folder=None) -> Trajectory:
    """:func:`granjax.simulate`, from an exported program kept in ``folder`` when one
    with the same structure exists (written there otherwise). ``folder=None``: the
    compilation cache's folder; no folder (cache disabled): plain ``simulate``."""
    from ._cache import cache_dir
    from ..driver import simulate

    folder = cache_dir() if folder is None else Path(folder)
    if folder is None or not _own_classes_only(law):
        return simulate(law, params, program, state0, options)
    law, params, program, state0, options = prepare(law, params, program, state0, options)
    params, state0, options = as_leaves((params, state0, options))
    params = {k: np.asarray(v, dtype=float) for k, v in params.items()}
    # the internal variables' structure only (no eager op runs)
    x0 = jax.eval_shape(law.init_internal, params, state0.sigma, state0.v) if state0.x is None else state0.x
    return call_exported("simulate", integrate, (law, params, program, state0, options),
                         trajectory_unflatten(x0), folder)
