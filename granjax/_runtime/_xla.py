"""The one XLA setting the command line applies: XLA:CPU's classic kernel emitters.

A driver program is one diffrax while loop whose body holds a few hundred tiny fused
kernels (3-vectors, 3x3 solves, event conditions). On XLA:CPU with jaxlib 0.10 the new
fusion emitters compile each of them much more slowly than the classic emitters do, and
the kernels they produce are no faster here: with ``--xla_cpu_use_fusion_emitters=false``
a driver program compiles in about two thirds of the time, runs as fast or faster, and
gives the same results (benchmarks/RESULTS.md has the measurements).

(The fusion emitters' compile cost on XLA:CPU is a known upstream problem, e.g.
openxla/xla#41173.)

``import granjax`` leaves ``XLA_FLAGS`` alone (it would change how XLA compiles a host
program's own computations); the command line and the test suite apply the flag, and a
library user opts in with :func:`granjax.configure_runtime`.

XLA reads ``XLA_FLAGS`` once, when JAX creates its CPU backend (the first computation,
not ``import jax``). So :func:`prefer_classic_cpu_emitters` appends the flag only

* when the backend has not started yet (otherwise it would have no effect);
* when ``XLA_FLAGS`` does not already name the flag (the user's choice wins);
* on the jaxlib versions it was measured on (0.10.x): XLA aborts the process on a flag
  it does not know, so an untested jaxlib is left alone;
* unless ``GRANJAX_XLA_DEFAULTS=0``.
"""

from __future__ import annotations

import os

from ._cache import switched_off

FLAG = "--xla_cpu_use_fusion_emitters=false"
#: jaxlib versions ``[low, high)`` on which the flag exists and was measured
TESTED = ((0, 10), (0, 11))


def _version(text: str) -> tuple[int, ...]:
    out = []
    for part in text.split(".")[:3]:
        digits = "".join(ch for ch in part if ch.isdigit())
        if not digits:
            break
        out.append(int(digits))
    return tuple(out)


def _backend_started() -> bool:
    try:
        from jax._src import xla_bridge
    except ImportError:  # pragma: no cover - a JAX without this module: assume started
        return True
    return bool(getattr(xla_bridge, "_backends", {"?": None}))


def prefer_classic_cpu_emitters(environ=None, jaxlib_version: str | None = None, started: bool | None = None) -> bool:
    """Append :data:`FLAG` to ``XLA_FLAGS`` where it is safe and useful (module
    docstring); returns whether it did. ``environ``, ``jaxlib_version`` and ``started``
    default to this process's."""
    environ = os.environ if environ is None else environ
    if switched_off(environ.get("GRANJAX_XLA_DEFAULTS")):
        return False
    flags = environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" in flags:
        return False
    if jaxlib_version is None:
        import jaxlib

        jaxlib_version = jaxlib.__version__
    if not TESTED[0] <= _version(jaxlib_version)[:2] < TESTED[1]:
        return False
    if _backend_started() if started is None else started:
        return False
    environ["XLA_FLAGS"] = f"{flags} {FLAG}".strip()
    return True
