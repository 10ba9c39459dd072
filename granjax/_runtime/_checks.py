"""equinox's run-time checks in granjax's own processes: NaN, not a host callback.

``eqx.error_if`` (mode ``EQX_ON_ERROR=raise``, equinox's default) puts a host callback
into the compiled program. One sits in every derivative of a driver run: optimistix's
``implicit_jvp``, which differentiates an event time through the root finder, checks its
linear solve that way. A program that holds a host callback

* is never kept by JAX's persistent compilation cache, so a fit's residual Jacobian
  would be compiled afresh by every ``granjax calibrate``;
* cannot be serialized by ``jax.export``, so its tracing would be repeated too.

granjax reports failures as data, never as exceptions from inside a program (diffrax
runs with ``throw=False``; failed runs carry status codes; a fit stops on a non-finite
loss). So the command line sets equinox's checks to ``nan`` for its whole process,
before it traces anything (:func:`prefer_nan_checks`): a check that fails returns NaN
(which the run then reports) instead of raising, and no program holds a callback.
Results are identical wherever no check fails.

It is a setting of the process, not of a scope: equinox reads it when a check is
traced, and lineax's linear solve, once traced, is reused by every later derivative of
the same shapes, whatever the mode then. The library leaves the user's process alone;
``EQX_ON_ERROR=nan`` in its environment gives a user's own derivatives of
:func:`granjax.simulate` the same caching (docs/api.md). A user's explicit
``EQX_ON_ERROR`` is never overridden.
"""

from __future__ import annotations

import os

from .._private import equinox_errors as _errors_module


def mode() -> str:
    """The mode equinox's checks are traced with now (``raise``, ``nan``, ...)."""
    mod = _errors_module()
    return "unknown" if mod is None else mod.EQX_ON_ERROR


def prefer_nan_checks() -> bool:
    """Set equinox's checks to ``nan`` for the rest of this process (the command line
    does, before it traces); returns whether it did: not where the user set
    ``EQX_ON_ERROR``, nor where equinox keeps the mode elsewhere."""
    mod = _errors_module()
    if mod is None or "EQX_ON_ERROR" in os.environ:
        return False
    mod.EQX_ON_ERROR = "nan"
    return True
