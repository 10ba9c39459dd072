"""Calibration: exact-gradient fitting of a law to lab tests (SPEC §6).

Each test is simulated along its own measured path (drained at its cell pressure,
undrained, oedometric with its loading / unloading / reloading segments) and compared at
``n_points`` measured values of its controlling variable (``eps1``; ``sig1`` for the
oedometer). Tests of one kind and one segment count form a **group** that is simulated
in one ``vmap`` (one compilation, whatever the number of tests).

Residuals, per test and compared quantity, are ``w_test w_qty (model - data) / (scale
sqrt(n_points))``; ``scale`` is the test's largest |value| for stresses and the group's
largest range for strains and void ratios, so tests of very different length and
stress level count alike.

Fitting works in unconstrained coordinates ``theta``: ``phi = lo + (hi - lo) sigmoid(theta)``
for bounded parameters, ``exp(theta)`` for positive ones. Two methods:

- ``"lm"`` (default): Levenberg-Marquardt on the residual Jacobian from ``jax.jacfwd``
  through diffrax (``ForwardMode``), i.e. exact derivatives; a handful of parameters make
  forward mode cheap;
- ``"adam"``: optax Adam on the sum of squares with ``jax.grad`` (checkpointed reverse
  mode), then a short LM polish.

Measured on 4 synthetic drained tests (0.5 % noise, 6 parameters, 2 cores): LM reaches
the minimum (loss 1.737286e-4) in 7 iterations / 14 Jacobian evaluations (67 s with
compile); 200 Adam steps plus the LM polish reach the same minimum in 101 s. LM is the
default.
Standard errors come from ``s^2 (J^T J)^-1`` in physical parameters with
``s^2 = SSR / (m - k)``.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..driver import _stage as st
from .._runtime._export import call_exported, trajectory_unflatten
from ._labdata import LabTest
from .._status import Status
from ..driver._simulate import MaterialState, Options, simulate
from .._state import as_leaves

# --- parameter spaces ------------------------------------------------------------------
def fit_bounds(law, overrides=None) -> dict:
    """The box a fit searches for each of ``law``'s parameters (its parameter table's
    ``bounds``; ``None``: positive and unbounded, mapped with ``exp``), with ``overrides``
    (``{name: (lo, hi)}``) on top."""
    out = {k: p.bounds for k, p in law.parameter_table().items()}
    out.update(overrides or {})
    return out


COMPARED = {"drained": ("q", "epsv"), "undrained": ("q", "p"), "oedometric": ("e",)}
STRESS_LIKE = {"q", "p", "sig1", "sig3"}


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
        return {k: (float(self.lo[i]), float(self.hi[i])) if self.bounded[i] else None
                for i, k in enumerate(self.names)}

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


# --- measured paths as programs ----------------------------------------------------------
def _segments(x):
    """Monotone segments of an oedometer's sig1: list of (start, end, direction)."""
    d = np.sign(np.diff(x))
    d[d == 0] = 1
    cuts = [0] + [i + 1 for i in range(1, len(d)) if d[i] != d[i - 1]] + [len(x) - 1]
    return [(cuts[j], cuts[j + 1], int(d[cuts[j]])) for j in range(len(cuts) - 1) if cuts[j + 1] > cuts[j]]


class _Prepared(eqx.Module):
    """A group of tests simulated in one vmap: arrays are leaves, the rest static."""

    kind: str = eqx.field(static=True)
    n_seg: int = eqx.field(static=True)
    program: st.Program
    state0: MaterialState          # batched over tests
    stops: jnp.ndarray             # (n_tests, n_seg)
    x: jnp.ndarray                 # (n_tests, N) measured control values
    seg: jnp.ndarray               # (n_tests, N) segment index of each point
    data: dict                     # quantity -> (n_tests, N)
    weight: dict                   # quantity -> (n_tests,)
    tests: tuple = eqx.field(static=True, default=())


FIT_OPTIONS = Options(rtol=1e-6, atol=1e-8, n_save=201, adjoint="forward")
OEDO_MIN_STRESS = 5.0  # kPa: the law needs sigma > 0; oedometer records start at zero


def initial_sigma(test: LabTest):
    """Initial principal stresses of a test's simulation: isotropic ``p0`` (oedometer:
    ``sig1 = max(first sig1, 5 kPa)``, ``sig3 = sig1 / 2``)."""
    if test.kind == "oedometric":
        s1 = max(float(test.data["sig1"][0]), OEDO_MIN_STRESS)
        return jnp.array([s1, 0.5 * s1, 0.5 * s1])
    return jnp.full((3,), float(test.p0))


def _program_for(test: LabTest, rate=1e-3):
    if test.kind == "drained":
        return st.program(st.drained_triaxial(rate, f"eps1 >= {float(test.data['eps1'][-1])}")), 1
    if test.kind == "undrained":
        return st.program(st.undrained(rate, f"eps1 >= {float(test.data['eps1'][-1])}")), 1
    sig = np.maximum(test.data["sig1"], OEDO_MIN_STRESS * 1.001)
    stages = []
    for a, b, d in _segments(sig):
        stages.append(st.oedometric(d * 1.0, f"sig1 {'>=' if d > 0 else '<='} {float(sig[b])}"))
    return st.program(stages), len(stages)


def _stops_of(test):
    if test.kind != "oedometric":
        return [float(test.data["eps1"][-1])]
    sig = np.maximum(test.data["sig1"], OEDO_MIN_STRESS * 1.001)
    return [float(sig[b]) for a, b, d in _segments(sig)]


def _pick(test: LabTest, n_points):
    ctrl = test.data[test.control]
    if test.kind == "oedometric":
        idx = np.unique(np.round(np.linspace(0, len(ctrl) - 1, n_points)).astype(int))
        idx = np.resize(idx, n_points)
        return np.sort(idx)
    targets = np.linspace(ctrl[0], ctrl[-1], n_points)
    return np.clip(np.searchsorted(ctrl, targets), 0, len(ctrl) - 1)


def prepare(tests, n_points=40, weights=None, quantity_weights=None, law=None, params=None, kind_weights=None):
    """Group tests (kind, segment count) and sample ``n_points`` per test. A residual's
    weight is ``weights[test id] * quantity_weights[quantity] * kind_weights[kind]``
    (each 1 where not given): ``kind_weights`` balance a joint fit of drained, undrained
    and oedometric tests."""
    weights = weights or {}
    quantity_weights = quantity_weights or {}
    kind_weights = kind_weights or {}
    groups = {}
    for t in tests:
        prog, n_seg = _program_for(t)
        groups.setdefault((t.kind, n_seg), []).append((t, prog))
    out = []
    for (kind, n_seg), items in groups.items():
        qtys = COMPARED[kind]
        xs, segs, stops, sigmas, vs = [], [], [], [], []
        data = {q: [] for q in qtys}
        for t, _ in items:
            idx = _pick(t, n_points)
            ctrl = t.data[t.control]
            if kind == "oedometric":
                sig = np.maximum(t.data["sig1"], OEDO_MIN_STRESS * 1.001)
                seg_of = np.zeros(len(sig), dtype=int)
                for j, (a, b, d) in enumerate(_segments(sig)):
                    seg_of[a + (1 if j else 0): b + 1] = j
                xs.append(sig[idx])
                segs.append(seg_of[idx])
            else:
                xs.append(ctrl[idx])
                segs.append(np.zeros(n_points, dtype=int))
            for q in qtys:
                if q not in t.data:
                    raise ValueError(f"test {t.id}: no column {q!r} to compare for a {kind} test")
                data[q].append(t.data[q][idx])
            stops.append(_stops_of(t))
            sigmas.append(initial_sigma(t))
            vs.append(1.0 + t.e0)
        w = {}
        for q in qtys:
            arr = np.asarray(data[q])
            if q in STRESS_LIKE:
                scale = np.max(np.abs(arr), axis=1)
            else:
                scale = np.full(len(items), np.max(np.ptp(arr, axis=1)))
            scale = np.where(scale > 0, scale, 1.0)
            w[q] = jnp.asarray(
                np.array([weights.get(t.id, 1.0) for t, _ in items]) * quantity_weights.get(q, 1.0)
                * kind_weights.get(kind, 1.0)
                / (scale * np.sqrt(n_points))
            )
        state0 = MaterialState(sigma=jnp.asarray(np.stack(sigmas)), eps=jnp.zeros((len(items), 3)),
                               v=jnp.asarray(vs), x=None)
        out.append(_Prepared(kind=kind, n_seg=n_seg, program=items[0][1].structural(), state0=state0,
                             stops=jnp.asarray(stops), x=jnp.asarray(np.stack(xs)), seg=jnp.asarray(np.stack(segs)),
                             data={q: jnp.asarray(np.stack(v)) for q, v in data.items()}, weight=w,
                             tests=tuple(t for t, _ in items)))
    return out


def _with_stops(program, stops):
    return st.Program(stages=tuple(_replace_stop(s, stops[k]) for k, s in enumerate(program.stages)))


def _replace_stop(stage, value):
    return eqx.tree_at(lambda s: s.until.value, stage, jnp.asarray(value, dtype=float))


def _interp_column(tr, x, seg, kind, quantity, n_seg):
    """Model ``quantity`` at measured control values ``x`` (segment ``seg``)."""
    valid = tr.valid
    col = tr.e if quantity == "e" else tr.column(quantity)
    if kind != "oedometric":
        xp = jax.lax.cummax(jnp.where(valid, tr.eps[:, 0], -jnp.inf))
        xp = jnp.where(jnp.isfinite(xp), xp, tr.eps[0, 0])
        return jnp.interp(x, xp, col)
    out = jnp.zeros_like(x)
    s1 = tr.sigma[:, 0]
    for k in range(n_seg):
        in_k = valid & (tr.stage == k)
        # loading segments have increasing s1, unloading decreasing: interpolate on +-s1
        sign = jnp.where(jnp.sum(jnp.where(in_k, jnp.sign(jnp.gradient(s1)), 0.0)) >= 0, 1.0, -1.0)
        xp = jax.lax.cummax(jnp.where(in_k, sign * s1, -1e30))
        out = jnp.where(seg == k, jnp.interp(sign * x, xp, col), out)
    return out


def group_trajectories(law, params, g: _Prepared, options):
    """Trajectories of every test of a group along its measured path (one vmap)."""

    def one(sigma, v, stops):
        prog = _with_stops(g.program, stops)
        return simulate(law, params, prog, MaterialState(sigma=sigma, eps=jnp.zeros(3), v=v, x=None), options)

    return jax.vmap(one)(g.state0.sigma, g.state0.v, g.stops)


def model_values(tr, g: _Prepared):
    """Model values of every compared quantity at the sampled points (batched trajectories)."""
    def one(tr_i, x, seg):
        return {q: _interp_column(tr_i, x, seg, g.kind, q, g.n_seg) for q in g.data}

    return jax.vmap(one)(tr, g.x, g.seg)


def group_model(law, params, g: _Prepared, options):
    """``(values, status)`` of a group: model values at the sampled points, stage status."""
    tr = group_trajectories(law, params, g, options)
    return model_values(tr, g), tr.status


def jit_key(groups):
    """Groups without what must not key a compilation: the tests themselves (objects,
    compared by identity) leave, their arrays stay leaves."""
    return [dataclasses.replace(g, tests=()) for g in groups]


_group_trajectories = eqx.filter_jit(group_trajectories)


def group_trajectories_jit(law, params, g: _Prepared, options):
    """:func:`group_trajectories` under one ``filter_jit`` (reused by scores, plots,
    reports), from an exported program where the command line enabled them
    (:func:`granjax._aot.call_exported`)."""
    params, options = as_leaves(({k: np.asarray(v, dtype=float) for k, v in params.items()}, options))
    x0 = jax.eval_shape(law.init_internal, params, g.state0.sigma[0], g.state0.v[0])  # its structure
    return call_exported("group_trajectories", _group_trajectories, (law, params, jit_key([g])[0], options),
                         trajectory_unflatten(x0))


def group_model_jit(law, params, g: _Prepared, options):
    tr = group_trajectories_jit(law, params, g, options)
    return model_values(tr, g), tr.status


def residual_fn(law, base_params, space, groups, options):
    """Residual vector as a function of ``theta`` (``space``: a :class:`Space`, or a tuple
    of names for physical coordinates)."""
    to_phys = space.to_phys if isinstance(space, Space) else (lambda th: {k: th[i] for i, k in enumerate(space)})

    def r(theta):
        return residuals(law, dict(base_params, **to_phys(theta)), groups, options)

    return r


def residuals(law, params, groups, options=FIT_OPTIONS):
    """The weighted residual vector of prepared test ``groups`` (:func:`prepare`): model
    minus data at every sampled point, scaled per test and quantity. A pure JAX function
    of ``law`` and ``params``: differentiate it with respect to the parameters, or to a
    law's own arrays (a neural nu-law) with ``eqx.filter_grad`` (use
    ``Options(adjoint="reverse")`` for many parameters)."""
    parts = []
    for g in groups:
        vals, _ = group_model(law, params, g, options)
        for q in g.data:
            parts.append(((vals[q] - g.data[q]) * g.weight[q][:, None]).ravel())
    return jnp.concatenate(parts)


@eqx.filter_jit
def _residuals_and_jacobian(law, base, space, groups, options, theta):
    """``(r, dr/dtheta)`` in one forward-mode pass (the value rides along as ``aux``):
    one compilation per problem structure, reused by every start, iteration and fit."""

    def r(th):
        res = residuals(law, dict(base, **space.to_phys(th)), groups, options)
        return res, res

    J, res = jax.jacfwd(r, has_aux=True)(theta)
    return res, J


@eqx.filter_jit
def _loss_and_grad(law, base, space, groups, options, theta):
    return jax.value_and_grad(lambda th: jnp.sum(residuals(law, dict(base, **space.to_phys(th)), groups, options) ** 2))(theta)


# --- optimisers ---------------------------------------------------------------------------
#: Why an optimiser stopped (``FitResult.stop_reason``, ``fit.json``).
STOP_REASONS = {
    "ftol": "the relative loss change fell below ftol",
    "xtol": "the step fell below xtol (relative to |theta|)",
    "gtol": "the gradient norm |J^T r| fell below gtol |r|^2",
    "no_improvement": "no damped step lowered the loss, down to steps below xtol (a local minimum to round-off)",
    "max_iter": "the iteration cap was reached before convergence (the fit is not converged)",
    "non_finite": "the loss or its gradient became non-finite",
    "prediction": "nothing fitted (a prediction with given parameters)",
}


def levenberg_marquardt(r_and_J, theta, max_iter=60, ftol=1e-7, xtol=1e-8, gtol=1e-7, lam0=1e-3, log=None,
                        on_iter=None):
    """Levenberg-Marquardt with Marquardt scaling; ``r_and_J(theta) -> (r, J)``.

    Stops on the first of: relative loss change ``< ftol``, step ``< xtol (1 + |theta|)``,
    gradient ``|J^T r|_inf < gtol |r|^2`` (a stationary point, in the unbounded
    coordinates), no damped step lowering the loss, ``max_iter``. Returns
    ``(theta, loss, history, n_eval, stop_reason)``. ``on_iter(theta, loss, history)``
    is called after every accepted step (the calibration job's checkpoint).
    """
    r, J = r_and_J(theta)
    loss = float(r @ r)
    if not np.isfinite(loss):
        return theta, loss, [loss], 1, "non_finite"
    lam = lam0
    history = [loss]
    n_eval = 1
    reason = "max_iter"
    for it in range(max_iter):
        A = J.T @ J
        g = J.T @ r
        if float(jnp.max(jnp.abs(g))) < gtol * max(loss, 1e-300):
            reason = "gtol"
            break
        D = jnp.diag(jnp.maximum(jnp.diag(A), 1e-12))
        improved = False
        # Raise the damping until a step lowers the loss or the step is negligible: only
        # then is there no descent left (a fixed number of tries from a small lambda stops
        # short, with the step still nearly Gauss-Newton's: issue 15's Cam-clay fit). A
        # non-finite step (a NaN in J) ends it too: no damping makes it finite.
        while True:
            step = -jnp.linalg.solve(A + lam * D, g)
            size = float(jnp.linalg.norm(step))
            if not np.isfinite(size) or size < xtol * (1.0 + float(jnp.linalg.norm(theta))):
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
            reason = "no_improvement"
            break
        rel = (loss - loss_new) / max(loss, 1e-300)
        small_step = float(jnp.linalg.norm(step)) < xtol * (1.0 + float(jnp.linalg.norm(theta)))
        theta, r, J, loss = theta_new, r_new, J_new, loss_new
        lam = max(lam / 3.0, 1e-12)
        history.append(loss)
        if log:
            log(f"    LM {it + 1:3d}  loss {loss:.6e}  lambda {lam:.1e}  |step| {float(jnp.linalg.norm(step)):.2e}")
        if on_iter is not None:
            on_iter(theta, loss, history)
        if rel < ftol:
            reason = "ftol"
            break
        if small_step:
            reason = "xtol"
            break
    if log:
        log(f"    LM stopped: {reason} ({STOP_REASONS[reason]})")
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
            return best[1], best[0], history, i + 1, "non_finite"
        upd, state = opt.update(g, state)
        theta = optax.apply_updates(theta, upd)
        if log and (i % 20 == 0 or i == steps - 1):
            log(f"    Adam {i:4d}  loss {loss:.6e}")
    return best[1], best[0], history, steps, "max_iter"


@dataclass
class FitResult:
    law: object
    params: dict
    free: tuple
    theta: jnp.ndarray
    loss: float
    se: dict
    correlation: np.ndarray
    starts: list
    history: list
    groups: list
    seconds: float
    n_residuals: int
    method: str
    #: why the best start's optimiser stopped (a key of :data:`STOP_REASONS`)
    stop_reason: str = "none"
    #: convergence diagnostics: gradient norm, condition number of J^T J, parameters on
    #: a bound (their standard errors are meaningless there)
    diagnostics: dict = dataclasses.field(default_factory=dict)


#: A parameter closer to a bound than this (relative to the bound interval) is "on" it.
ON_BOUND = 1e-3


def diagnose(space, theta, r, J_theta, J_phys):
    """Convergence diagnostics at the optimum (SPEC §6; issue 15)."""
    g = np.asarray(J_theta).T @ np.asarray(r)
    A = J_phys.T @ J_phys
    with np.errstate(all="ignore"):
        sv = np.linalg.svd(np.nan_to_num(A), compute_uv=False) if A.size else np.zeros(0)
    cond = float(sv[0] / sv[-1]) if sv.size and sv[-1] > 0 else float("inf") if sv.size else float("nan")
    phys = space.to_phys(theta)
    on_bound = []
    for k in space.names:
        b = space.bounds[k]
        if b is None:
            continue
        lo, hi = b
        x = float(phys[k])
        if min(x - lo, hi - x) < ON_BOUND * (hi - lo):
            on_bound.append(k)
    return {"grad_norm": float(np.max(np.abs(g))) if g.size else 0.0,
            "grad_norm_relative": float(np.max(np.abs(g)) / max(float(np.asarray(r) @ np.asarray(r)), 1e-300))
            if g.size else 0.0,
            "cond_JtJ": cond, "on_bound": on_bound}


def standard_errors(J, ssr, held):
    """Standard errors and correlations of the parameters from the Jacobian ``J`` of the
    residuals in physical parameters at the optimum (``ssr``: their sum of squares).

    A parameter on a bound (``held``) has no meaningful standard error (NaN): its column
    (where the bounded map saturates, ``dphi/dtheta -> 0``, it is not even finite) is left
    out, and the others' errors are those with it held at its value."""
    m, k = J.shape
    keep = np.array([not h for h in held], dtype=bool) & np.all(np.isfinite(J), axis=0)
    se, corr = np.full(k, np.nan), np.full((k, k), np.nan)
    idx = np.flatnonzero(keep)
    if idx.size:
        Jk = J[:, idx]
        s2 = ssr / max(m - idx.size, 1)
        try:
            cov = s2 * np.linalg.inv(Jk.T @ Jk)
        except np.linalg.LinAlgError:
            return se, corr
        sk = np.sqrt(np.clip(np.diag(cov), 0, None))
        se[idx] = sk
        with np.errstate(all="ignore"):
            corr[np.ix_(idx, idx)] = cov / np.outer(sk, sk)
    return se, corr


def fit(law, tests, free=None, start=None, bounds=None, n_points=40, method="lm", starts=1, seed=0,
        max_iter=60, weights=None, quantity_weights=None, options=None, log=print, on_iter=None, kind_weights=None):
    """Fit ``free`` parameters of ``law`` to ``tests``; returns a :class:`FitResult`.

    ``on_iter(start, params, loss, history)`` is called after every accepted step with the
    physical parameters reached (a checkpoint: ``granjax calibrate`` writes it to
    ``progress.json`` so that an interrupted fit loses nothing and ``--resume`` goes on).
    """
    t0 = time.perf_counter()
    base = dict(law.default_params())
    base.update(start or {})
    free = tuple(free or law.default_free() or base)
    unknown = [k for k in free if k not in base]
    if unknown:
        raise ValueError(f"fit: free parameter(s) {unknown} not parameters of law {law.name!r} "
                         f"({', '.join(law.parameter_names())})")
    space = Space(free, fit_bounds(law, bounds))
    for k in free:
        b = space.bounds[k]
        if b is not None and not (b[0] < float(base[k]) < b[1]):
            raise ValueError(f"fit: start {k} = {base[k]} outside its bounds {b}")
    law.check_param_values(base)
    options = options or FIT_OPTIONS
    groups = prepare(tests, n_points, weights, quantity_weights, kind_weights=kind_weights)
    key_groups = jit_key(groups)
    base_leaves = as_leaves({k: jnp.asarray(v, dtype=float) for k, v in base.items()})
    options = as_leaves(options)

    # exported where the command line enables it (its programs hold no host callback,
    # granjax/_checks.py); otherwise a plain call
    def r_and_J(th):
        return call_exported("residuals_and_jacobian", _residuals_and_jacobian,
                             (law, base_leaves, space, key_groups, options, th))

    theta0 = space.to_theta(base)
    rng = np.random.default_rng(seed)
    results = []
    if method not in ("lm", "adam"):
        raise ValueError(f"fit: method = {method!r}; use 'lm' or 'adam'")
    for s in range(starts):
        th = theta0 if s == 0 else theta0 + jnp.asarray(rng.normal(0.0, 0.5, theta0.shape))
        if log:
            log(f"  start {s + 1}/{starts}: " + ", ".join(f"{k}={float(v):.4g}" for k, v in space.to_phys(th).items()))
        hook = None
        if on_iter is not None:
            def hook(t, loss, hist, s=s):
                on_iter(s, dict(base, **{k: float(v) for k, v in space.to_phys(t).items()}), loss, list(hist))
        if method == "lm":
            th, loss, hist, n_eval, reason = levenberg_marquardt(r_and_J, th, max_iter=max_iter, log=log,
                                                                 on_iter=hook)
        else:
            rev = dataclasses.replace(options, adjoint="reverse")

            def lg(t):
                return _loss_and_grad(law, base_leaves, space, key_groups, rev, t)

            th, loss, hist, n_eval, _ = adam(lg, th, steps=max_iter * 5, log=log, on_iter=hook)
            th, loss, hist2, n2, reason = levenberg_marquardt(r_and_J, th, max_iter=10, log=log, on_iter=hook)
            hist, n_eval = hist + hist2, n_eval + n2
        results.append(dict(theta=th, loss=loss, history=hist, n_eval=n_eval, stop_reason=reason,
                            params={k: float(v) for k, v in space.to_phys(th).items()}))
    best = min(results, key=lambda d: d["loss"] if np.isfinite(d["loss"]) else np.inf)
    params = dict(base, **best["params"])
    # standard errors in physical parameters, by the chain rule from the same Jacobian:
    # dr/dphi = dr/dtheta / (dphi/dtheta) (the map is diagonal)
    r_opt, J_theta = r_and_J(best["theta"])
    dphi = np.asarray(jax.jvp(space.to_phys_vector, (best["theta"],), (jnp.ones_like(best["theta"]),))[1])
    J = np.asarray(J_theta) / np.where(dphi != 0, dphi, np.nan)[None, :]
    m = J.shape[0]
    ssr = float(np.sum(np.asarray(r_opt) ** 2))
    diagnostics = diagnose(space, best["theta"], r_opt, J_theta, J)
    se, corr = standard_errors(J, ssr, [name in diagnostics["on_bound"] for name in free])
    return FitResult(law=law, params=params, free=free, theta=best["theta"], loss=ssr,
                     se={name: float(se[i]) for i, name in enumerate(free)}, correlation=corr,
                     starts=[{k_: v for k_, v in d.items() if k_ != "theta"} for d in results],
                     history=best["history"], groups=groups, seconds=time.perf_counter() - t0,
                     n_residuals=m, method=method, stop_reason=best["stop_reason"], diagnostics=diagnostics)


# --- scores and predictions -----------------------------------------------------------------
def prediction(law, params, tests, n_points=40, weights=None, quantity_weights=None, options=None, kind_weights=None):
    """``law`` with ``params`` on ``tests``, nothing fitted, as a :class:`FitResult` with no
    free parameter (its loss on the same residuals as :func:`fit`): the comparison of a
    report when a law is predicted, not refitted."""
    t0 = time.perf_counter()
    params = {k: float(v) for k, v in dict(law.default_params(), **params).items() if k in law.parameter_names()}
    law.check_param_values(params)
    groups = prepare(tests, n_points, weights, quantity_weights, kind_weights=kind_weights)
    r = residuals(law, params, groups, options or FIT_OPTIONS)
    return FitResult(law=law, params=params, free=(), theta=jnp.zeros(0), loss=float(r @ r), se={},
                     correlation=np.zeros((0, 0)), starts=[], history=[], groups=groups,
                     seconds=time.perf_counter() - t0, n_residuals=int(r.size), method="none (prediction)",
                     stop_reason="prediction")


def simulate_test(law, params, test: LabTest, options=None):
    """Simulate one test along its measured path; returns the trajectory."""
    prog, _ = _program_for(test)
    sigma0 = initial_sigma(test)
    state0 = MaterialState(sigma=sigma0, eps=jnp.zeros(3), v=jnp.asarray(1.0 + test.e0), x=None)
    return simulate(law, params, prog, state0, options or FIT_OPTIONS)


def scores(law, params, tests, n_points=40, options=None):
    """R^2 and RMSE per test and compared quantity (at the sampled points)."""
    options = options or FIT_OPTIONS
    out = {}
    for g in prepare(tests, n_points):
        vals, status = group_model_jit(law, params, g, options)
        for i, t in enumerate(g.tests):
            d = {}
            for q in g.data:
                y = np.asarray(g.data[q][i])
                f = np.asarray(vals[q][i])
                ss_res = float(np.sum((f - y) ** 2))
                ss_tot = float(np.sum((y - y.mean()) ** 2))
                d[q] = {"R2": 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan"),
                        "RMSE": float(np.sqrt(ss_res / len(y)))}
            d["status"] = [Status(int(s)).name for s in np.asarray(status[i])]  # per stage
            out[t.id] = d
    return out
