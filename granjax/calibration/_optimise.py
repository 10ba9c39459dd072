"""The optimisers of a fit, on host arrays: Levenberg-Marquardt on exact residual
Jacobians (the default), and optax's Adam on the gradient of the sum of squares
(followed by a short LM polish in :func:`granjax.fit`)."""

from __future__ import annotations

import numpy as np

from .._status import StopReason


#: Why an optimiser stopped, by name (``fit.json``'s strings): :class:`~granjax.StopReason`'s messages.
STOP_REASONS = {r.value: r.message for r in StopReason}


#: A parameter whose residual-Jacobian column is below this fraction of the largest column
#: is not informed by the fitted tests: round-off, not the data, would decide its steps.
NOT_INFORMED = 1e-8


def not_informed(J, rtol=NOT_INFORMED):
    """The columns of ``J`` (a boolean per parameter) whose norm is at most ``rtol`` times
    the largest finite column norm: the parameters no residual depends on beyond round-off.
    A column holding a NaN is not negligible (its parameter is not held but reported)."""
    c = np.linalg.norm(np.asarray(J, dtype=float), axis=0)
    finite = c[np.isfinite(c)]
    top = float(finite.max()) if finite.size else 0.0
    return c <= rtol * top


def _on_host(r_and_J):
    """``r_and_J`` returning NumPy arrays."""
    def f(theta):
        r, J = r_and_J(theta)
        return np.asarray(r), np.asarray(J)

    return f


def levenberg_marquardt(r_and_J, theta, max_iter=60, ftol=1e-7, xtol=1e-8, gtol=1e-7, lam0=1e-3, log=None,
                        on_iter=None):
    """Levenberg-Marquardt with Marquardt scaling; ``r_and_J(theta) -> (r, J)``.

    Stops on the first of: relative loss change ``< ftol``, step ``< xtol (1 + |theta|)``,
    gradient ``|J^T r|_inf < gtol |r|^2`` (a stationary point, in the unbounded
    coordinates), no damped step lowering the loss, ``max_iter``. A parameter no
    residual depends on (:func:`not_informed`: its column is round-off against the
    largest) takes no step: the scaling's floor would let round-off move it anywhere. Returns
    ``(theta, loss, history, n_eval, stop_reason)``. ``on_iter(theta, loss, history)``
    is called after every accepted step (the calibration job's checkpoint).
    """
    # NumPy throughout: an eager jax operation is a compilation the first time in a
    # process (a dozen of them, 0.5-3 s on a loaded machine, before a first fit's end)
    r_and_J = _on_host(r_and_J)
    theta = np.asarray(theta, dtype=float)
    r, J = r_and_J(theta)
    loss = float(r @ r)
    if not np.isfinite(loss):
        return theta, loss, [loss], 1, StopReason.NON_FINITE
    lam = lam0
    history = [loss]
    n_eval = 1
    reason = StopReason.MAX_ITER
    for it in range(max_iter):
        A = J.T @ J
        g = J.T @ r
        if float(np.max(np.abs(g))) < gtol * max(loss, 1e-300):
            reason = StopReason.GTOL
            break
        moved = ~not_informed(J)
        A_m = A[np.ix_(moved, moved)]
        D = np.diag(np.maximum(np.diag(A_m), 1e-12))
        improved = False
        # Raise the damping until a step lowers the loss or the step is negligible: only
        # then is there no descent left (a fixed number of tries from a small lambda stops
        # short, with the step still nearly Gauss-Newton's, as a Cam-clay fit on sand showed). A
        # non-finite step (a NaN in J) ends it too: no damping makes it finite.
        while True:
            step = np.zeros_like(theta)
            step[moved] = -np.linalg.solve(A_m + lam * D, g[moved])
            size = float(np.linalg.norm(step))
            if not np.isfinite(size) or size < xtol * (1.0 + float(np.linalg.norm(theta))):
                break
            theta_new = theta + step
            r_new, J_new = r_and_J(theta_new)
            n_eval += 1
            loss_new = float(r_new @ r_new)
            if np.isfinite(loss_new) and loss_new < loss:
                improved = True
                break
            lam *= 4.0
        if not improved:
            reason = StopReason.NO_IMPROVEMENT
            break
        rel = (loss - loss_new) / max(loss, 1e-300)
        small_step = float(np.linalg.norm(step)) < xtol * (1.0 + float(np.linalg.norm(theta)))
        theta, r, J, loss = theta_new, r_new, J_new, loss_new
        lam = max(lam / 3.0, 1e-12)
        history.append(loss)
        if log:
            log(f"    LM {it + 1:3d}  loss {loss:.6e}  lambda {lam:.1e}  |step| {float(np.linalg.norm(step)):.2e}")
        if on_iter is not None:
            on_iter(theta, loss, history)
        if rel < ftol:
            reason = StopReason.FTOL
            break
        if small_step:
            reason = StopReason.XTOL
            break
    if log:
        log(f"    LM stopped: {reason} ({reason.message})")
    return theta, loss, history, n_eval, reason


def adam(loss_and_grad, theta, steps=200, lr=0.05, log=None, on_iter=None):
    import optax

    opt = optax.adam(lr)
    state = opt.init(theta)
    best = (np.inf, theta)
    history = []
    for i in range(steps):
        loss, g = loss_and_grad(theta)
        loss = float(loss)
        history.append(loss)
        if np.isfinite(loss) and loss < best[0]:
            best = (loss, theta)
            if on_iter is not None:
                on_iter(theta, loss, history)
        if not np.all(np.isfinite(np.asarray(g))):
            return best[1], best[0], history, i + 1, StopReason.NON_FINITE
        upd, state = opt.update(g, state)
        theta = optax.apply_updates(theta, upd)
        if log and (i % 20 == 0 or i == steps - 1):
            log(f"    Adam {i:4d}  loss {loss:.6e}")
    return best[1], best[0], history, steps, StopReason.MAX_ITER
