"""Numerical options and the initial material state."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np


def _is_traced(tree):
    return any(isinstance(a, jax.core.Tracer) for a in jax.tree_util.tree_leaves(tree))


def array_module(*values):
    """jax where any of ``values`` is traced, NumPy otherwise: granjax builds stages and
    initial states from concrete values on NumPy (no eager jax op, each kind of which is
    an XLA compile the first time in a process)."""
    return jnp if _is_traced(values) else np


def as_leaves(tree):
    """Every Python number of ``tree`` made a float64 scalar array (under ``filter_jit`` a
    Python number is static: a new value would recompile). NumPy's: making it runs no
    eager jax op (each kind of which is an XLA compile the first time in a process)."""
    return jax.tree_util.tree_map(
        lambda a: np.float64(a) if isinstance(a, (int, float)) and not isinstance(a, bool) else a,
        tree,
    )


class Options(eqx.Module):
    """Numerical options.

    ``rtol``/``atol``: PID step-size control on ``(sigma [kPa], eps, v)``;
    ``event_tol``: tolerance of the Newton root finder that locates stop conditions;
    these three are leaves (new values never recompile). Static, because they change
    the compiled program's shape: ``max_steps`` (per stage phase), ``n_save`` (saved
    points per stage phase, uniform in time, from the dense output) and ``adjoint``
    (``"reverse"`` or ``"forward"``).
    """

    rtol: float = 1e-8
    atol: float = 1e-10
    max_steps: int = eqx.field(static=True, default=4096)
    n_save: int = eqx.field(static=True, default=101)
    adjoint: str = eqx.field(static=True, default="reverse")
    event_tol: float = 1e-12

    def __check_init__(self):
        if self.adjoint not in ("reverse", "forward"):
            raise ValueError(f"options.adjoint = {self.adjoint!r}; use 'reverse' or 'forward'")
        if self.n_save < 2:
            raise ValueError(f"options.n_save = {self.n_save}; needs at least 2")
        if not _is_traced((self.rtol, self.atol)) and not (self.rtol > 0 and self.atol > 0):
            raise ValueError(f"options.rtol = {self.rtol}, atol = {self.atol}: both must be > 0")


class MaterialState(eqx.Module):
    """Initial state: principal effective stresses, strains, specific volume, internal."""

    sigma: jnp.ndarray
    eps: jnp.ndarray
    v: jnp.ndarray
    x: object = None


def initial_state(p=None, sigma=None, e=None, v=None, eps=None) -> MaterialState:
    """Build a :class:`MaterialState` from ``p`` (isotropic) or ``sigma``, and ``e`` or ``v``."""
    if (p is None) == (sigma is None):
        raise ValueError("initial: give exactly one of p or sigma")
    if (e is None) == (v is None):
        raise ValueError("initial: give exactly one of e or v")
    xp = array_module(p, sigma, e, v, eps)
    if sigma is None:
        sigma = xp.full((3,), 1.0) * xp.asarray(p, dtype=float)
    sigma = xp.asarray(sigma, dtype=float)
    if sigma.shape != (3,):
        raise ValueError(f"initial: sigma must have 3 principal components, got shape {sigma.shape}")
    v = 1.0 + xp.asarray(e, dtype=float) if v is None else xp.asarray(v, dtype=float)
    eps = xp.zeros(3) if eps is None else xp.asarray(eps, dtype=float)
    return MaterialState(sigma=sigma, eps=eps, v=v, x=None)


