"""The driver's numerical options."""

from __future__ import annotations

import equinox as eqx

from .._state import _is_traced


#: the derivative modes: ``"auto"`` (``jax.grad``/``jax.vjp``, in forward mode for a few
#: perturbed scalars, :mod:`granjax.driver._adjoint`), ``"reverse"`` (diffrax's
#: ``RecursiveCheckpointAdjoint``) and ``"forward"`` (``ForwardMode``: ``jax.jacfwd``/``jax.jvp``)
ADJOINTS = ("auto", "reverse", "forward")


class Options(eqx.Module):
    """Numerical options.

    ``rtol``/``atol``: PID step-size control on ``(sigma [kPa], eps, v)``;
    ``event_tol``: relative and absolute tolerance on the time of an event (a stop
    condition, the bifurcation), located by bisection (:mod:`granjax.driver._events`);
    these three are leaves (new values never recompile). Static, because they change
    the compiled program's shape: ``max_steps`` (per stage phase), ``n_save`` (saved
    points per stage phase, uniform in time, from the dense output) and ``adjoint``
    (``"auto"``, ``"reverse"`` or ``"forward"``: :data:`ADJOINTS`).
    """

    rtol: float = 1e-8
    atol: float = 1e-10
    max_steps: int = eqx.field(static=True, default=4096)
    n_save: int = eqx.field(static=True, default=101)
    adjoint: str = eqx.field(static=True, default="auto")
    event_tol: float = 1e-12

    def __check_init__(self):
        if self.adjoint not in ADJOINTS:
            raise ValueError(f"options.adjoint = {self.adjoint!r}; use one of {', '.join(map(repr, ADJOINTS))}")
        if self.n_save < 2:
            raise ValueError(f"options.n_save = {self.n_save}; needs at least 2")
        if not _is_traced((self.rtol, self.atol)) and not (self.rtol > 0 and self.atol > 0):
            raise ValueError(f"options.rtol = {self.rtol}, atol = {self.atol}: both must be > 0")
