"""The space a fit searches: each free parameter's box from the law's parameter table, and
the map between physical parameters ``phi`` and unconstrained coordinates ``theta``:
``phi = lo + (hi - lo) sigmoid(theta)`` for bounded parameters, ``exp(theta)`` for
positive unbounded ones."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._jit import filter_jit


def fit_bounds(law, overrides=None) -> dict:
    """The box a fit searches for each of ``law``'s parameters (its parameter table's
    ``bounds``; ``None``: positive and unbounded, mapped with ``exp``), with ``overrides``
    (``{name: (lo, hi)}``) on top."""
    out = {k: p.bounds for k, p in law.parameter_table().items()}
    out.update(overrides or {})
    return out


class Space(eqx.Module):
    """Map between physical parameters ``phi`` and unconstrained ``theta``: ``phi = lo +
    (hi - lo) sigmoid(theta)`` on a bounded parameter, ``exp(theta)`` on an unbounded one.
    Names and which parameters are bounded are static; the bounds are leaves."""

    names: tuple = eqx.field(static=True)
    bounded: tuple = eqx.field(static=True)
    lo: jnp.ndarray
    hi: jnp.ndarray

    def __init__(self, names, bounds):
        self.names = tuple(names)
        b = [bounds.get(k) for k in self.names]
        self.bounded = tuple(x is not None for x in b)
        self.lo = jnp.asarray([x[0] if x is not None else 0.0 for x in b], dtype=float)
        self.hi = jnp.asarray([x[1] if x is not None else 1.0 for x in b], dtype=float)

    @property
    def bounds(self):
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)  # on the host: no eager op per entry
        return {k: (float(lo[i]), float(hi[i])) if self.bounded[i] else None for i, k in enumerate(self.names)}

    # one compiled program for the map (and one for its derivative), where the fit calls
    # it eagerly (each iteration's log, the standard errors' chain rule): eagerly, each of
    # its operations was a compile of its own the first time in a process
    @filter_jit
    def to_phys_vector(self, theta):
        # clipped so that a parameter driven to its bound stays strictly inside it
        sig = self.lo + (self.hi - self.lo) * jax.nn.sigmoid(jnp.clip(theta, -30.0, 30.0))
        return jnp.where(jnp.asarray(self.bounded), sig, jnp.exp(jnp.where(jnp.asarray(self.bounded), 0.0, theta)))

    def to_phys(self, theta):
        phi = self.to_phys_vector(theta)
        return {k: phi[i] for i, k in enumerate(self.names)}

    def to_theta(self, phys):
        th = []
        for i, k in enumerate(self.names):
            x = float(phys[k])
            if not self.bounded[i]:
                th.append(np.log(x))
            else:
                lo, hi = float(self.lo[i]), float(self.hi[i])
                u = np.clip((x - lo) / (hi - lo), 1e-9, 1 - 1e-9)
                th.append(np.log(u / (1 - u)))
        return jnp.asarray(th)
