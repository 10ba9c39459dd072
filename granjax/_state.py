"""The material state (stresses, strains, specific volume, internal variables) and the
rule that builds it from concrete values on NumPy: below both the laws and the driver."""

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


class MaterialState(eqx.Module):
    """Initial state: principal effective stresses, strains, specific volume, internal."""

    sigma: jnp.ndarray
    eps: jnp.ndarray
    v: jnp.ndarray
    x: object = None


def initial_stress(p=None, sigma=None):
    """The initial principal stresses from ``p`` (isotropic) or ``sigma`` (three values):
    the one rule every way of building a state follows (:func:`initial_state`, Cam-clay's
    consolidated states, the TOML reader).

    Raises:
        ValueError: neither or both given, or ``sigma`` not three components.
    """
    if (p is None) == (sigma is None):
        raise ValueError("initial: give exactly one of p or sigma")
    xp = array_module(p, sigma)
    if sigma is None:
        sigma = xp.full((3,), 1.0) * xp.asarray(p, dtype=float)
    sigma = xp.asarray(sigma, dtype=float)
    if sigma.shape != (3,):
        raise ValueError(f"initial: sigma must have 3 principal components, got shape {sigma.shape}")
    return sigma


def check_initial_values(sigma, v) -> None:
    """The domain every initial state must lie in, on concrete values: finite principal
    stresses, each > 0 (kPa, compression positive), and a specific volume > 1.

    Raises:
        ValueError: naming the field and the value.
    """
    sigma = np.asarray(sigma, dtype=float)
    if not np.all(np.isfinite(sigma)):
        raise ValueError(f"initial: sigma = {sigma.tolist()} is not finite")
    if not np.all(sigma > 0):
        raise ValueError(f"initial: sigma = {sigma.tolist()}: every principal stress must be > 0 (kPa)")
    v = float(np.asarray(v))
    if not np.isfinite(v) or v <= 1.0:
        raise ValueError(f"initial: v = {v} (e = {v - 1:g}); the specific volume must be > 1")


def initial_state(p=None, sigma=None, e=None, v=None, eps=None) -> MaterialState:
    """Build a :class:`MaterialState` from ``p`` (isotropic) or ``sigma``, and ``e`` or ``v``.

    Args:
        p: isotropic initial stress (kPa).
        sigma: principal initial stresses ``(s1, s2, s3)`` (kPa).
        e: initial void ratio.
        v: initial specific volume ``1 + e``.
        eps: initial strains (default zero).

    Returns:
        The state, on NumPy where every value is concrete.

    Raises:
        ValueError: neither or both of ``p`` and ``sigma``, or of ``e`` and ``v``.
    """
    sigma = initial_stress(p, sigma)
    if (e is None) == (v is None):
        raise ValueError("initial: give exactly one of e or v")
    xp = array_module(sigma, e, v, eps)
    v = 1.0 + xp.asarray(e, dtype=float) if v is None else xp.asarray(v, dtype=float)
    eps = xp.zeros(3) if eps is None else xp.asarray(eps, dtype=float)
    return MaterialState(sigma=sigma, eps=eps, v=v, x=None)
