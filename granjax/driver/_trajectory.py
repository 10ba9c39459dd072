"""Trajectories: the saved points of a program, their columns, and :func:`check`."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._status import SimulationError, Status
from .._conventions import mean_stress, volumetric_strain
from ._names import COLUMNS as COLUMNS



class Trajectory(eqx.Module):
    """Saved points of a whole program (fixed shape; ``valid`` marks real points).

    Per point: ``stage, t, sigma (.,3), eps (.,3), v, zone, n_admissible, branch,
    u_excess, q, eta, epsq, valid``. Per stage: ``status`` (a :class:`granjax.Status` code),
    ``t_end``, ``branch_taken``.
    """

    stage: jnp.ndarray
    t: jnp.ndarray
    sigma: jnp.ndarray
    eps: jnp.ndarray
    v: jnp.ndarray
    zone: jnp.ndarray
    n_admissible: jnp.ndarray
    branch: jnp.ndarray
    u_excess: jnp.ndarray
    q: jnp.ndarray
    eta: jnp.ndarray
    epsq: jnp.ndarray
    valid: jnp.ndarray
    status: jnp.ndarray
    t_end: jnp.ndarray
    x: object = None

    @property
    def p(self):
        return mean_stress(self.sigma)

    @property
    def epsv(self):
        return volumetric_strain(self.eps)

    @property
    def e(self):
        return self.v - 1.0

    def column(self, name):
        """One output column by name (all points, valid or not)."""
        if name in COLUMNS and name[:3] not in ("sig", "eps") or name in ("epsv", "epsq"):
            return getattr(self, name)
        if name in ("sig1", "sig2", "sig3"):
            return self.sigma[..., int(name[-1]) - 1]
        if name in ("eps1", "eps2", "eps3"):
            return self.eps[..., int(name[-1]) - 1]
        raise KeyError(f"unknown column {name!r}; columns are {', '.join(COLUMNS)}")

    def columns(self, valid_only=True) -> dict:
        """All output columns as numpy arrays (only valid points by default)."""
        # on host copies: NumPy computes the derived columns (p, epsv, e) without eager
        # jax ops, each of which is a compile the first time in a process
        host = jax.tree_util.tree_map(np.asarray, self)
        mask = host.valid if valid_only else slice(None)
        return {c: np.asarray(host.column(c))[mask] for c in COLUMNS}

    def final(self, name):
        """Value of a column at the last valid point."""
        idx = jnp.max(jnp.where(self.valid, jnp.arange(self.valid.shape[-1]), -1))
        return self.column(name)[idx]

    def ok(self):
        return jnp.all(self.status == Status.OK.code)



def _moved_away(cols, k, until) -> str:
    """A hint when stage ``k`` drove its stop quantity away from the stop value (a rate
    of the wrong sign), else ``""``."""
    quantity = getattr(until, "quantity", None)
    rows = np.flatnonzero(np.asarray(cols["stage"]) == k)
    if quantity not in cols or rows.size < 2:
        return ""
    first, last = (float(cols[quantity][rows[i]]) for i in (0, -1))
    if until.residual(last) >= until.residual(first):
        return ""
    return (f"; {quantity} moved away from the stop value {float(until.value):g} (from {first:.6g} to {last:.6g}): "
            f"the sign of the stage's rate sets its direction; reverse it")


def check(trajectory: Trajectory, program=None) -> Trajectory:
    """Raise :class:`SimulationError` if any stage failed (keeps the partial trajectory)."""
    status = np.asarray(trajectory.status)
    if status.ndim != 1:
        bad = np.argwhere(status != Status.OK.code)
        if bad.size:
            raise SimulationError(
                f"{bad.shape[0]} stage run(s) failed in the batch (first: batch index {bad[0][:-1].tolist()}, "
                f"stage {bad[0][-1]}: {Status.describe(status[tuple(bad[0])])})",
                trajectory, status=status,
            )
        return trajectory
    for k, s in enumerate(status):
        if s != Status.OK.code:
            cols = trajectory.columns()
            name = program.stages[k].name if program is not None else f"#{k}"
            until = f" (until {program.stages[k].until})" if program is not None else ""
            last = {c: float(cols[c][-1]) for c in ("t", "eps1", "sig1", "sig3", "p", "q", "v")} if len(cols["t"]) else {}
            where = ", ".join(f"{c}={val:.6g}" for c, val in last.items())
            msg = f"stage {k} ({name}){until} failed: {Status.describe(s)}"
            if s == Status.LEFT_DOMAIN.code:
                msg += " (sigma_i > 0 required)"
            msg += f"; state reached: {where}"
            if program is not None and s in (Status.T_MAX.code, Status.MAX_STEPS.code):
                msg += _moved_away(cols, k, program.stages[k].until)
            raise SimulationError(msg, trajectory, stage=k, status=int(s))
    return trajectory
