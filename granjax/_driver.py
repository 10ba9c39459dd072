"""The mixed-control driver: ``simulate(law, params, program, state0)`` (SPEC §4-5, §8).

At every right-hand-side evaluation the driver builds, for each zone of the law, the
6x6 mixed system

    [ S  E ] [dsig]   [b(t)]
    [ A  B ] [deps] = [ 0  ]

(rows normalised to unit length), solves it, keeps the zones whose admissibility
``g_sig.dsig + g_eps.deps >= 0`` holds and takes the first. The state
``y = (sigma, eps, v, x)`` is integrated with diffrax (Tsit5, PID step control with
``rtol``/``atol`` from :class:`Options`); ``dv = -v depsv``.

Stages end on their stop condition, located by a diffrax event with a Newton root
finder; the next stage starts from the state reached. Because Runge-Kutta steps and
their dense output are linear combinations of right-hand sides, the imposed rows hold
at every saved point to round-off.

**Undrained bifurcation.** In stages with ``bifurcation`` set, a third event watches
the sign of the (row-normalised) determinant of the mixed system. When it vanishes
(``nu = 1/2`` for the isotropic law: every stress increment along ``(1,1,1)`` leaves the
strain unchanged), ``"characteristic"`` continues the stage in a second phase that
replaces the degenerate row by ``ds1 - r* ds3 = 0`` with ``r* = s1/s3`` reached (the
paper's rule: follow ``q = M s3``). ``"through"`` keeps the rows and integrates across
the singular point (the increments stay bounded there; only the point itself is
degenerate). The column ``branch`` records 0 (before), 1 (on the characteristic line)
or 2 (past the bifurcation on the ``through`` branch).

**Adjoints.** ``Options(adjoint="reverse")`` (default) uses diffrax's
``RecursiveCheckpointAdjoint`` (``jax.grad``, ``jax.vjp``); ``adjoint="forward"`` uses
``ForwardMode`` (``jax.jacfwd``, ``jax.jvp``), usually best for a handful of
parameters. Event times are differentiated through the root finder.
"""

from __future__ import annotations

import itertools

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from . import _errors as err
from ._conventions import deviator, deviatoric_strain, mean_stress, volumetric_strain
from ._law import AbstractLaw
from ._stage import Program, Stage

COLUMNS = (
    "stage", "t", "eps1", "eps2", "eps3", "sig1", "sig2", "sig3", "p", "q", "eta",
    "epsv", "epsq", "v", "e", "zone", "branch", "u_excess", "n_admissible",
)


class Options(eqx.Module):
    """Numerical options (all static).

    ``rtol``/``atol``: PID step-size control on ``(sigma [kPa], eps, v)``;
    ``max_steps``: per stage phase; ``n_save``: saved points per stage phase (uniform
    in time, from the dense output); ``adjoint``: ``"reverse"`` or ``"forward"``;
    ``event_tol``: tolerance of the Newton root finder that locates stop conditions.
    """

    rtol: float = eqx.field(static=True, default=1e-8)
    atol: float = eqx.field(static=True, default=1e-10)
    max_steps: int = eqx.field(static=True, default=4096)
    n_save: int = eqx.field(static=True, default=101)
    adjoint: str = eqx.field(static=True, default="reverse")
    event_tol: float = eqx.field(static=True, default=1e-12)

    def __check_init__(self):
        if self.adjoint not in ("reverse", "forward"):
            raise ValueError(f"options.adjoint = {self.adjoint!r}; use 'reverse' or 'forward'")
        if self.n_save < 2:
            raise ValueError(f"options.n_save = {self.n_save}; needs at least 2")
        if not (self.rtol > 0 and self.atol > 0):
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
    if sigma is None:
        sigma = jnp.full((3,), 1.0) * jnp.asarray(p, dtype=float)
    sigma = jnp.asarray(sigma, dtype=float)
    if sigma.shape != (3,):
        raise ValueError(f"initial: sigma must have 3 principal components, got shape {sigma.shape}")
    v = 1.0 + jnp.asarray(e, dtype=float) if v is None else jnp.asarray(v, dtype=float)
    eps = jnp.zeros(3) if eps is None else jnp.asarray(eps, dtype=float)
    return MaterialState(sigma=sigma, eps=eps, v=v, x=None)


class Trajectory(eqx.Module):
    """Saved points of a whole program (fixed shape; ``valid`` marks real points).

    Per point: ``stage, t, sigma (.,3), eps (.,3), v, zone, n_admissible, branch,
    u_excess, q, eta, epsq, valid``. Per stage: ``status`` (see ``granjax._errors``),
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
        direct = {"stage", "t", "v", "zone", "branch", "u_excess", "q", "eta", "epsq", "n_admissible",
                  "p", "epsv", "e"}
        if name in direct:
            return getattr(self, name)
        if name in ("sig1", "sig2", "sig3"):
            return self.sigma[..., int(name[-1]) - 1]
        if name in ("eps1", "eps2", "eps3"):
            return self.eps[..., int(name[-1]) - 1]
        raise KeyError(f"unknown column {name!r}; columns are {', '.join(COLUMNS)}")

    def columns(self, valid_only=True) -> dict:
        """All output columns as numpy arrays (only valid points by default)."""
        mask = np.asarray(self.valid) if valid_only else slice(None)
        return {c: np.asarray(self.column(c))[mask] for c in COLUMNS}

    def final(self, name):
        """Value of a column at the last valid point."""
        idx = jnp.max(jnp.where(self.valid, jnp.arange(self.valid.shape[-1]), -1))
        return self.column(name)[idx]

    def ok(self):
        return jnp.all(self.status == err.OK)


def _mixed_matrices(S, E, A, B):
    """Row- and column-equilibrated mixed matrices of every zone.

    The stress columns are scaled by ``s = |B| / |A|`` (a stiffness, kPa) so that the
    unknowns ``(dsig / s, deps)`` are of one size; then every row is normalised. The
    determinant of the result is O(1) and changes sign where the system is singular.
    """
    nA = jnp.linalg.norm(A, axis=(1, 2))
    nB = jnp.linalg.norm(B, axis=(1, 2))
    scale = jnp.where((nA > 0) & (nB > 0), nB / jnp.where(nA > 0, nA, 1.0), 1.0)
    top = jnp.concatenate([S[None] * scale[:, None, None], jnp.broadcast_to(E, B.shape)], axis=2)
    bottom = jnp.concatenate([A * scale[:, None, None], B], axis=2)
    M = jnp.concatenate([top, bottom], axis=1)
    norms = jnp.linalg.norm(M, axis=-1, keepdims=True)
    return M / norms, norms, scale


def _permutations(n):
    perms = np.array(list(itertools.permutations(range(n))))
    inversions = np.array([sum(p[i] > p[j] for i in range(n) for j in range(i + 1, n)) for p in perms])
    return perms, np.where(inversions % 2 == 0, 1.0, -1.0)


_PERMS6, _SIGNS6 = _permutations(6)


def polynomial_det(M):
    """Leibniz determinant of a 6x6 matrix: a polynomial, so its derivative stays finite
    at singular matrices (``jnp.linalg.det``'s JVP is NaN there, which breaks the
    implicit differentiation of the bifurcation event)."""
    return jnp.sum(jnp.prod(M[np.arange(6)[None, :], _PERMS6], axis=1) * _SIGNS6)


def increments(law, params, S, E, b, sigma, v, x, before_switch=False):
    """Solve the mixed system for every zone, pick the admissible one.

    ``before_switch`` (a boolean scalar): the phase watches the law's switch, so only
    :meth:`~granjax.AbstractLaw.zones_before_switch` are allowed.

    Returns ``(dsig, deps, zone, n_admissible, det)`` where ``det`` is the determinant
    of the equilibrated system of the chosen zone (its sign change marks the
    bifurcation).
    """
    zones = law.zones(params, sigma, v, x)
    if law.max_switches:
        restricted = law.zones_before_switch(zones)
        zones = jax.tree_util.tree_map(lambda a, b_: jnp.where(before_switch, a, b_), restricted, zones)
    # Entries of one zone id share (A, B) (the Zones contract): solve each system once.
    ids = None if zones.ids is None else np.asarray(zones.ids)
    if ids is None:
        first = inverse = np.arange(zones.A.shape[0])
    else:
        uniq, first, inverse = np.unique(ids, return_index=True, return_inverse=True)
    Mn, norms, scale = _mixed_matrices(S, E, zones.A[first], zones.B[first])
    rhs = jnp.concatenate([b, jnp.zeros(3)])
    rhs_n = rhs[None, :] / norms[..., 0]
    d = jnp.linalg.solve(Mn, rhs_n[..., None])[..., 0][inverse]
    scale = scale[inverse]
    dsig, deps = d[:, :3] * scale[:, None], d[:, 3:]
    d = jnp.concatenate([dsig, deps], axis=1)
    crit = jnp.sum(zones.g_sig * dsig[:, None, :], axis=-1) + jnp.sum(zones.g_eps * deps[:, None, :], axis=-1)
    size = (jnp.linalg.norm(zones.g_sig, axis=-1) + jnp.linalg.norm(zones.g_eps, axis=-1)) * (
        jnp.linalg.norm(d, axis=-1)[:, None]
    )
    admissible = jnp.all(crit >= -1e-10 * size, axis=-1)
    if zones.active is not None:
        admissible = admissible & zones.active
    if ids is None:
        n_adm = jnp.sum(admissible)
    else:
        n_adm = sum(jnp.any(admissible[ids == i]) for i in uniq).astype(int)
    zone = jnp.where(n_adm > 0, jnp.argmax(admissible), jnp.argmax(jnp.min(crit, axis=-1)))
    det = polynomial_det(Mn[jnp.asarray(inverse)[zone]])
    reported = zone if zones.ids is None else jnp.asarray(zones.ids)[zone]
    return dsig[zone], deps[zone], reported, n_adm, det


def response(law, params, stage: Stage, sigma, v, x=None, tau=0.0):
    """Instantaneous increments ``(dsig, deps, zone, n_admissible)`` of a stage at a state.

    The exact tangent response of the mixed system (per unit ``t``), e.g. the
    dilatancy ``-depsv/deps1`` at the origin of a drained test.
    """
    sigma = jnp.asarray(sigma, dtype=float)
    v = jnp.asarray(v, dtype=float)
    x = law.init_internal(params, sigma, v) if x is None else x
    dsig, deps, zone, n_adm, _ = increments(law, params, stage.S, stage.E, stage.rate(tau), sigma, v, x)
    return dsig, deps, zone, n_adm


def _quantities(y, t, u_ref, q_kind):
    sigma, eps, v, _ = y
    p = mean_stress(sigma)
    q = deviator(sigma, q_kind)
    return {
        "t": t, "eps1": eps[0], "eps2": eps[1], "eps3": eps[2],
        "sig1": sigma[0], "sig2": sigma[1], "sig3": sigma[2], "p": p, "q": q, "eta": q / p,
        "r": sigma[0] / sigma[2], "epsv": volumetric_strain(eps),
        "epsq": deviatoric_strain(eps, q_kind), "v": v, "e": v - 1.0,
        "u_excess": u_ref - sigma[2],
    }


class _Phase(eqx.Module):
    S: jnp.ndarray
    E: jnp.ndarray
    stage: Stage
    t_stage0: jnp.ndarray
    u_ref: jnp.ndarray
    watch_switch: jnp.ndarray = eqx.field(default_factory=lambda: jnp.asarray(False))


def _rhs(law, params):
    def f(t, y, phase):
        sigma, eps, v, x = y
        b = phase.stage.rate(t - phase.t_stage0)
        dsig, deps, zone, _, _ = increments(law, params, phase.S, phase.E, b, sigma, v, x, phase.watch_switch)
        dv = -v * jnp.sum(deps)
        dx = law.internal_rate(params, sigma, v, x, dsig, deps, zone)
        return dsig, deps, dv, dx

    return f


def _solve_phase(law, params, phase, y0, t0, t1, bifurcation, options):
    """One diffeqsolve from ``t0`` to at most ``t1``; ends on the stop condition, leaving
    the domain, losing every zone, the bifurcation (if watched) or a law switch (if
    ``phase.watch_switch``)."""
    stage = phase.stage
    q_kind = stage.q_kind

    def stop_fn(t, y, args, **kw):
        return stage.until.residual(_quantities(y, t, args.u_ref, q_kind)[stage.until.quantity])

    def domain_fn(t, y, args, **kw):
        sigma, _, v, x = y
        return law.domain(params, sigma, v, x)

    def bif_fn(t, y, args, **kw):
        sigma, _, v, x = y
        b = stage.rate(t - args.t_stage0)
        return increments(law, params, args.S, args.E, b, sigma, v, x, args.watch_switch)[4]

    def no_zone_fn(t, y, args, **kw):
        sigma, _, v, x = y
        b = stage.rate(t - args.t_stage0)
        return increments(law, params, args.S, args.E, b, sigma, v, x, args.watch_switch)[3] == 0

    def switch_fn(t, y, args, **kw):
        sigma, _, v, x = y
        return jnp.where(args.watch_switch, law.switch(params, sigma, v, x), -1.0)

    switching = law.max_switches > 0
    cond = (stop_fn, domain_fn, no_zone_fn) + ((bif_fn,) if bifurcation else ()) + (
        (switch_fn,) if switching else ())
    root = optx.Newton(rtol=options.event_tol, atol=options.event_tol)
    adjoint = dfx.ForwardMode() if options.adjoint == "forward" else dfx.RecursiveCheckpointAdjoint()
    sol = dfx.diffeqsolve(
        dfx.ODETerm(_rhs(law, params)),
        dfx.Tsit5(),
        t0,
        t1,
        None,
        y0,
        args=phase,
        saveat=dfx.SaveAt(steps=True, dense=True),
        stepsize_controller=dfx.PIDController(
            rtol=options.rtol, atol=options.atol,
            jump_ts=None if stage.table_t is None else phase.t_stage0 + stage.table_t,
        ),
        event=dfx.Event(cond, root_finder=root),
        max_steps=options.max_steps,
        throw=False,
        adjoint=adjoint,
    )
    ts = sol.ts
    t_last = jnp.max(jnp.where(jnp.isfinite(ts), ts, t0))
    t_last = jnp.maximum(t_last, t0)
    grid = t0 + (t_last - t0) * jnp.linspace(0.0, 1.0, options.n_save)
    ys = jax.vmap(sol.evaluate)(grid)
    # The first point is the initial state itself (exact chaining between stages).
    ys = jax.tree_util.tree_map(lambda a, b0: a.at[0].set(b0), ys, y0)
    y_last = jax.tree_util.tree_map(lambda a: a[-1], ys)
    mask = sol.event_mask
    stop_hit, dom_hit, zone_lost = mask[0], mask[1], mask[2]
    bif_hit = mask[3] if bifurcation else jnp.asarray(False)
    switch_hit = mask[-1] if switching else jnp.asarray(False)
    res = sol.result
    ran_ok = (res == dfx.RESULTS.successful) | (res == dfx.RESULTS.event_occurred)
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in jax.tree_util.tree_leaves(y_last)]))
    status = jnp.where(
        stop_hit, err.OK,
        jnp.where(dom_hit, err.LEFT_DOMAIN, jnp.where(zone_lost, err.NO_ZONE,
                  jnp.where(bif_hit, err.BIFURCATED, jnp.where(switch_hit, err.SWITCHED,
                            jnp.where(ran_ok, err.T_MAX,
                                      jnp.where(res == dfx.RESULTS.max_steps_reached, err.MAX_STEPS,
                                                err.SOLVER_FAILURE)))))))
    status = jnp.where(finite, status, err.SOLVER_FAILURE)
    return grid, ys, y_last, t_last, status


def _characteristic_rows(S, E, bif_row, r_star):
    row = jnp.array([1.0, 0.0, 0.0]) - r_star * jnp.array([0.0, 0.0, 1.0])
    S = S.at[bif_row].set(row)
    E = E.at[bif_row].set(jnp.zeros(3))
    return S, E


def _points(law, params, phase, grid, ys, stage_index, branch, valid):
    """Output columns at the saved points; ``branch="through"`` labels points past the
    sign change of the mixed-system determinant with 2."""
    q_kind = phase.stage.q_kind

    def one(t, y):
        sigma, eps, v, x = y
        b = phase.stage.rate(t - phase.t_stage0)
        _, _, zone, n_adm, det = increments(law, params, phase.S, phase.E, b, sigma, v, x, phase.watch_switch)
        qs = _quantities(y, t, phase.u_ref, q_kind)
        return zone, n_adm, qs["q"], qs["eta"], qs["epsq"], qs["u_excess"], det

    zone, n_adm, q, eta, epsq, u, det = jax.vmap(one)(grid, ys)
    n = grid.shape[0]
    u = u if not phase.stage.drained else jnp.zeros_like(u)
    if branch == "through":
        branch_col = jnp.where(jnp.sign(det) * jnp.sign(det[0]) < 0, 2, 0)
    else:
        branch_col = jnp.full((n,), branch)
    return dict(
        stage=jnp.full((n,), stage_index), t=grid, sigma=ys[0], eps=ys[1], v=ys[2], x=ys[3],
        zone=zone, n_admissible=n_adm, branch=branch_col, u_excess=u, q=q,
        eta=eta, epsq=epsq, valid=jnp.full((n,), valid),
    )


def _run_rows(law, params, stage, S, E, y, t, t_stage0, u_ref, go, watch_bif, branch, stage_index,
              options):
    """Run one set of rows from ``(y, t)``: a phase, then up to ``law.max_switches``
    further phases, each started where the previous one met a law switch.

    Returns the output pieces, the status, the final state and time."""
    pieces = []
    status = jnp.asarray(err.SKIPPED)
    for j in range(1 + law.max_switches):
        watch_sw = (law.switch(params, y[0], y[2], y[3]) < -law.switch_tol) if law.max_switches else jnp.asarray(False)
        phase = _Phase(S=S, E=E, stage=stage, t_stage0=t_stage0, u_ref=u_ref, watch_switch=watch_sw)
        t1 = jnp.where(go, t_stage0 + stage.t_max, t)
        grid, ys, y_last, t_last, st_j = _solve_phase(law, params, phase, y, t, t1, watch_bif, options)
        pieces.append(_points(law, params, phase, grid, ys, stage_index, branch, go))
        status = jnp.where(go, st_j, status)
        y = jax.tree_util.tree_map(lambda a, b_: jnp.where(go, a, b_), y_last, y)
        t = jnp.where(go, t_last, t)
        go = go & (st_j == err.SWITCHED)
    status = jnp.where(status == err.SWITCHED, err.MAX_SWITCHES, status)
    return pieces, status, y, t


def _simulate(law: AbstractLaw, params, program: Program, state0: MaterialState, options: Options):
    law.check_params(params)
    sigma0 = jnp.asarray(state0.sigma, dtype=float)
    x0 = law.init_internal(params, sigma0, state0.v) if state0.x is None else state0.x
    y = (sigma0, jnp.asarray(state0.eps, dtype=float), jnp.asarray(state0.v, dtype=float), x0)
    t = jnp.asarray(0.0)
    alive = jnp.asarray(True)
    u_ref = sigma0[2]
    prev_drained = True
    pieces, statuses, t_ends = [], [], []
    for k, stage in enumerate(program.stages):
        if stage.drained or prev_drained:  # a run of undrained stages keeps its reference
            u_ref = y[0][2]
        prev_drained = stage.drained
        q0 = _quantities(y, t, u_ref, stage.q_kind)[stage.until.quantity]
        already = stage.until.residual(q0) >= 0.0
        watch = stage.bifurcation == "characteristic"
        label = "through" if stage.bifurcation == "through" else 0
        # The first phase is always output (a zero-length one for a skipped stage).
        pcs, status, y_last, t_last = _run_rows(
            law, params, stage, stage.S, stage.E, y, t, t, u_ref, alive & ~already, watch, label, k, options)
        pcs[0]["valid"] = jnp.full_like(pcs[0]["valid"], alive)
        pieces += pcs
        status = jnp.where(alive, jnp.where(already, err.ALREADY_MET, status), err.SKIPPED)
        if watch:
            # The paper's rule: leave the vertical, follow s1/s3 = r* reached.
            bif = alive & (status == err.BIFURCATED)
            r_star = y_last[0][0] / y_last[0][2]
            S2, E2 = _characteristic_rows(stage.S, stage.E, stage.bif_row, r_star)
            pcs, status2, y_last2, t_last2 = _run_rows(
                law, params, stage, S2, E2, y_last, t_last, t, u_ref, bif, False, 1, k, options)
            pieces += pcs
            status = jnp.where(bif, status2, status)
            y_last = jax.tree_util.tree_map(lambda a, b_: jnp.where(bif, a, b_), y_last2, y_last)
            t_last = jnp.where(bif, t_last2, t_last)
        statuses.append(status)
        t_ends.append(t_last)
        alive = alive & (status == err.OK)
        y, t = y_last, t_last
    cat = {key: jnp.concatenate([pc[key] for pc in pieces]) for key in pieces[0] if key != "x"}
    xs = jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *[pc["x"] for pc in pieces])
    return Trajectory(**cat, x=xs, status=jnp.stack(statuses), t_end=jnp.stack(t_ends))


_simulate_jit = eqx.filter_jit(_simulate)


def _is_concrete(tree):
    return not any(isinstance(a, jax.core.Tracer) for a in jax.tree_util.tree_leaves(tree))


def validate(law, params, program, state0):
    """Value checks on concrete inputs, with messages naming the field and the value."""
    if not isinstance(law, AbstractLaw):
        raise ValueError(f"law: expected a granjax law, got {type(law).__name__}")
    if not isinstance(program, Program):
        raise ValueError(f"program: expected a granjax Program, got {type(program).__name__}")
    law.check_params(params)
    if not _is_concrete((params, state0)):
        return
    law.check_param_values(params)
    sigma = np.asarray(state0.sigma, dtype=float)
    if not np.all(np.isfinite(sigma)):
        raise ValueError(f"initial: sigma = {sigma.tolist()} is not finite")
    if not np.all(sigma > 0):
        raise ValueError(f"initial: sigma = {sigma.tolist()}: every principal stress must be > 0 (kPa)")
    v = float(np.asarray(state0.v))
    if not np.isfinite(v) or v <= 1.0:
        raise ValueError(f"initial: v = {v} (e = {v - 1:g}); the specific volume must be > 1")
    x0 = law.init_internal(params, jnp.asarray(sigma), jnp.asarray(v)) if state0.x is None else state0.x
    law.check_state(params, sigma, v, x0)
    for i, st in enumerate(program.stages):
        if _is_concrete(st):
            rows = np.concatenate([np.asarray(st.S), np.asarray(st.E)], axis=1)
            if np.linalg.matrix_rank(rows) < 3:
                raise ValueError(
                    f"stages[{i}] ({st.name}): the control rows S|E are linearly dependent "
                    f"(rank {np.linalg.matrix_rank(rows)} < 3): {rows.tolist()}"
                )
            if not np.all(np.isfinite(rows)) or not np.all(np.isfinite(np.asarray(st.b))):
                raise ValueError(f"stages[{i}] ({st.name}): rows or rates are not finite")


def simulate(law, params, program, state0, options: Options | None = None) -> Trajectory:
    """Integrate ``program`` from ``state0`` with ``law`` and ``params``.

    Pure and jitted (``eqx.filter_jit``): composes with ``jax.vmap`` (over params,
    initial states, program values), ``jax.grad`` (``adjoint="reverse"``) and
    ``jax.jacfwd`` (``Options(adjoint="forward")``). A second call with new values of
    the same shapes does not recompile. Failures are per-stage ``status`` codes; call
    :func:`check` to raise them.
    """
    options = Options() if options is None else options
    validate(law, params, program, state0)
    # Python numbers would be static under filter_jit: make every number an array leaf.
    params, state0 = jax.tree_util.tree_map(
        lambda a: jnp.asarray(a, dtype=float) if isinstance(a, (int, float)) and not isinstance(a, bool) else a,
        (params, state0),
    )
    return _simulate_jit(law, params, program, state0, options)


def check(trajectory: Trajectory, program: Program | None = None) -> Trajectory:
    """Raise :class:`SimulationError` if any stage failed (keeps the partial trajectory)."""
    status = np.asarray(trajectory.status)
    if status.ndim != 1:
        bad = np.argwhere(status != err.OK)
        if bad.size:
            raise err.SimulationError(
                f"{bad.shape[0]} stage run(s) failed in the batch (first: batch index {bad[0][:-1].tolist()}, "
                f"stage {bad[0][-1]}: {err.MESSAGES[int(status[tuple(bad[0])])]})",
                trajectory, status=status,
            )
        return trajectory
    for k, s in enumerate(status):
        if s != err.OK:
            cols = trajectory.columns()
            name = program.stages[k].name if program is not None else f"#{k}"
            until = f" (until {program.stages[k].until})" if program is not None else ""
            last = {c: float(cols[c][-1]) for c in ("t", "eps1", "sig1", "sig3", "p", "q", "v")} if len(cols["t"]) else {}
            where = ", ".join(f"{c}={val:.6g}" for c, val in last.items())
            msg = f"stage {k} ({name}){until} failed: {err.MESSAGES[int(s)]}"
            if s == err.LEFT_DOMAIN:
                msg += " (sigma_i > 0 required)"
            msg += f"; state reached: {where}"
            raise err.SimulationError(msg, trajectory, stage=k, status=int(s))
    return trajectory
