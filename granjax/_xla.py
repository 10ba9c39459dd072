"""The XLA settings the command line applies: three XLA:CPU choices, measured.

A driver program is one diffrax while loop whose body holds a few hundred tiny fused
kernels (3-vectors, 3x3 solves, event conditions). With jaxlib 0.10, XLA:CPU makes three
choices for such kernels that cost more than they give here:

* **the new fusion emitters** compile each kernel much more slowly than the classic
  emitters do, and the kernels they produce are no faster: with
  ``--xla_cpu_use_fusion_emitters=false`` a driver program compiles in about two thirds
  of the time, runs as fast or faster, and gives the same results. (The fusion
  emitters' compile cost on XLA:CPU is a known upstream problem, e.g. openxla/xla#41173.)
* **YNNPACK reductions**: XLA hands each reduction (a norm, a sum over a 3-vector's
  entries) to a YNNPACK kernel of its own, which under ``vmap`` costs about 20 ns per
  output value, against a few for the same sum fused into XLA's own loop. With
  ``--xla_cpu_experimental_ynn_fusion_type=-reduce`` a batched drained path runs about a
  quarter faster and compiles in the same time (measured with ``python -m
  benchmarks.kernels``).
* **one call per kernel in a loop**: XLA:CPU runs each fused kernel of a loop body as a
  call of its own (a few tens of nanoseconds each, about 360 a Runge-Kutta step of a
  drained path), except in a loop whose body moves fewer bytes than a threshold (1 KiB
  by default), which it compiles, nested loops and all, into one function. A single
  path's loops (the step loop, the stage loop inside it, the event's root finder) move
  under 100 kB a trip;
  ``--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1000000`` makes
  them one function each: a single path runs about twice as fast, a derivative through
  it two to four times as fast, with the same results to round-off. A batch of 128 lanes or
  more moves more than the threshold and keeps its kernels, as it should: a loop
  compiled as one function runs on one thread, and a batch of 2 048 lanes made one ran
  about 40 % slower. Batches of a few lanes (a fit's tests) have their stage loop made
  one function. This setting has no per-program form (XLA takes its map of backend
  options from ``XLA_FLAGS`` only), so it reaches a library user through
  :func:`granjax.configure_runtime`.

``import granjax`` leaves ``XLA_FLAGS`` alone (it would change how XLA compiles a host
program's own computations); the command line and the test suite apply the flags, and a
library user opts in with :func:`granjax.configure_runtime`. Where the flags are not set
(a library user who never calls it, or calls it after JAX's first computation),
granjax's own calls made outside any trace (an eager ``simulate``, a sweep, a fit) carry
the first two settings as per-program compile options (:func:`compiler_options`, passed to
their ``jax.jit`` by :mod:`granjax._jit`): they compile as the command line's do, but
for the loops made one function, and nothing else in the process changes. JAX takes compile options on the outermost
jit only (it raises on a nested one), so a call inside a trace of the user's
(``jax.grad``, their own ``jax.jit``) stays a plain jit; the user's own jit can take
:func:`compiler_options` itself.

XLA reads ``XLA_FLAGS`` once, when JAX creates its CPU backend (the first computation,
not ``import jax``). So :func:`prefer_measured_cpu_flags` appends each flag only

* when the backend has not started yet (otherwise it would have no effect);
* when ``XLA_FLAGS`` does not already name the flag (the user's choice wins);
* on the jaxlib versions it was measured on (0.10.x): XLA aborts the process on a flag
  it does not know, so an untested jaxlib is left alone;
* unless ``GRANJAX_XLA_DEFAULTS=0``.
"""

from __future__ import annotations

import os

from ._env import switched_off
from ._private import backend_started as _backend_started

#: the bytes a loop body may move for XLA:CPU to compile the loop as one function (its
#: default is 1024): above a single path's loops, below a batch's of a few hundred lanes
SMALL_LOOP_BYTES = 1_000_000


def small_loop_setting(threshold: int = SMALL_LOOP_BYTES) -> str:
    """The backend option that sets that threshold, as ``xla_backend_extra_options``
    takes it."""
    return f"xla_cpu_small_while_loop_byte_threshold={int(threshold)}"


#: the settings, each as ``(name, value in XLA_FLAGS, value as a per-program compile
#: option)``. XLA:CPU's default YNNPACK fusions are dots and reductions: the flag's
#: ``-reduce`` takes reductions out, and an option names the set that is left.
SETTINGS = (
    ("xla_cpu_use_fusion_emitters", "false", False),
    ("xla_cpu_experimental_ynn_fusion_type", "-reduce", "LIBRARY_FUSION_TYPE_DOT"),
    # no per-program form: ``None`` (compile options cannot set a map of options)
    ("xla_backend_extra_options", small_loop_setting(), None),
)
#: the flags, each as ``(name, setting)``: a flag is left out where ``XLA_FLAGS`` names it
FLAGS = tuple((name, f"--{name}={flag}") for name, flag, _ in SETTINGS)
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


def _missing(environ, jaxlib_version):
    """The entries of :data:`SETTINGS` granjax may still apply: those ``XLA_FLAGS`` does
    not name; none with ``GRANJAX_XLA_DEFAULTS=0`` or on an untested jaxlib (XLA aborts
    on a flag, and rejects an option, it does not know)."""
    if switched_off(environ.get("GRANJAX_XLA_DEFAULTS")):
        return []
    flags = environ.get("XLA_FLAGS", "")
    missing = [entry for entry in SETTINGS if entry[0] not in flags]
    if not missing:
        return []
    if jaxlib_version is None:
        import jaxlib

        jaxlib_version = jaxlib.__version__
    if not TESTED[0] <= _version(jaxlib_version)[:2] < TESTED[1]:
        return []
    return missing


def prefer_measured_cpu_flags(environ=None, jaxlib_version: str | None = None, started: bool | None = None) -> bool:
    """Append the settings of :data:`FLAGS` to ``XLA_FLAGS`` where it is safe and
    useful (module docstring); returns whether it appended any. ``environ``,
    ``jaxlib_version`` and ``started`` default to this process's."""
    environ = os.environ if environ is None else environ
    missing = _missing(environ, jaxlib_version)
    if not missing or (_backend_started() if started is None else started):
        return False
    environ["XLA_FLAGS"] = " ".join([environ.get("XLA_FLAGS", "")] + [f"--{n}={flag}" for n, flag, _ in missing]).strip()
    return True


#: XLA's options for a program that runs once, for milliseconds (an evaluation's
#: trajectories, scored and drawn): LLVM without its optimisation passes, as
#: ``jax_disable_most_optimizations`` compiles. Such a program compiles in about half the
#: time and runs three to five times as long (milliseconds more), with the same results
#: to round-off; a program run many times (a fit's Jacobian, a sweep, a sampler, the
#: bands of an uncertainty) keeps the passes.
ONE_RUN = (("xla_backend_optimization_level", 0), ("xla_llvm_disable_expensive_passes", True))


def one_run_options() -> dict:
    """:data:`ONE_RUN` as ``jax.jit(..., compiler_options=...)`` takes them; ``{}`` where
    the process compiles every program so already (``jax_disable_most_optimizations``),
    so that a program run once is then the same program as any other."""
    import jax

    return {} if jax.config.values.get("jax_disable_most_optimizations") else dict(ONE_RUN)


def compiler_options(environ=None, jaxlib_version: str | None = None) -> dict:
    """The settings of :data:`SETTINGS` that ``XLA_FLAGS`` does not name, as
    ``jax.jit(..., compiler_options=...)`` takes them: ``{}`` where the flags are set
    (:func:`prefer_measured_cpu_flags` appended them, or the user named them: theirs
    wins), on an untested jaxlib (XLA rejects an option it does not know) and with
    ``GRANJAX_XLA_DEFAULTS=0``. ``environ`` and ``jaxlib_version`` default to this
    process's.

    Pass it to your own ``jax.jit`` around granjax calls: an outer jit compiles the whole
    program, granjax's calls inside it included, with the outer jit's options."""
    environ = os.environ if environ is None else environ
    return {name: option for name, _, option in _missing(environ, jaxlib_version) if option is not None}
