"""Every use of JAX's and equinox's private or unstable surface, in one place.

Each function here leans on something the libraries do not promise: a private module, a
private attribute, the wording of an error. ``tests/test_private.py`` checks each one on
the installed versions and fails where one no longer holds, instead of granjax silently
taking the fallback; no other module of granjax names ``jax._src`` or ``equinox._``
(a test greps for them). The versions these were checked on are the ones
``pyproject.toml`` accepts.
"""

from __future__ import annotations


def backend_started() -> bool:
    """Whether JAX has started its backends (after which ``XLA_FLAGS`` no longer take
    effect): JAX keeps them in ``jax._src.xla_bridge._backends``; where that is gone, a
    backend is assumed started (the safe answer: no flag is set too late)."""
    try:
        from jax._src import xla_bridge
    except ImportError:  # pragma: no cover - a JAX without this module
        return True
    return bool(getattr(xla_bridge, "_backends", {"?": None}))


def is_jvp_of_custom_vjp(err: TypeError) -> bool:
    """Whether ``err`` is JAX's refusal to push ``jax.jvp`` through a ``custom_vjp``
    function (JAX raises a plain ``TypeError``; only its wording tells it apart)."""
    text = str(err)
    return "forward-mode autodiff" in text and "custom_vjp" in text


def equinox_errors():
    """equinox's module that reads the mode of ``eqx.error_if`` at trace time (its
    ``EQX_ON_ERROR`` attribute), or None where it moved."""
    try:
        from equinox import _errors
    except ImportError:  # pragma: no cover - another equinox layout: leave it alone
        return None
    return _errors if isinstance(getattr(_errors, "EQX_ON_ERROR", None), str) else None


_CLEAN = []


def trace_state_clean() -> bool:
    """Whether no JAX trace is active (``jax._src.core.trace_state_clean``; checked once
    per call of a :func:`granjax._jit.leaf_jit` function, so looked up once). False where
    JAX moved it: the caller then takes its traced path, which is always correct."""
    if not _CLEAN:
        try:
            from jax._src.core import trace_state_clean as clean
        except ImportError:  # pragma: no cover - a JAX that moved it
            clean = None
        _CLEAN.append(clean)
    return _CLEAN[0] is not None and _CLEAN[0]()
