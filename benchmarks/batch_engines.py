"""What a batched engine other than ``vmap`` over the driver would buy.

``python -m benchmarks.batch_engines [--lanes N] [--repeats K]`` integrates one chunk of
``N`` drained paths (the benchmark's drained triaxial path to ``eps1 = 0.2``, the Evesque
law with ``M`` varied across the chunk, ``rtol = 1e-6``, the sweep's first-pass step
budget) in four ways, and prints one JSON line: each way's microseconds per lane (the
best of ``K`` calls of its compiled program), its steps, and its largest difference in
``q`` from the driver's, relative to the largest ``q``.

- ``driver_vmap``: ``jax.vmap`` over :func:`granjax.simulate`, what sweeps and fits run.
- ``lane_steps_batch_minor``: a shared-chunk engine. A loop of ours
  steps the chunk with diffrax's own ``Tsit5.step`` and ``PIDController.adapt_step_size``,
  vmapped over the lanes with the batch as the minor (last) axis. Each lane has its own
  step size, and keeps its steps' interpolation coefficients; its saved points are
  interpolated after the loop, as the driver does.
- ``shared_steps_batch_minor`` / ``shared_steps_batch_major``: the chunk as one system in
  one ``diffeqsolve``. Every lane takes the same steps; the worst lane's error steers them.

The three other ways run the one phase of this path, to its fixed end (a constant strain
rate reaches ``eps1 = 0.2`` at ``t = 200``). They watch no event, so they bound from
above what such an engine could gain; they are not a driver. The right-hand side is the
driver's own (``granjax.driver._phase``), vmapped over the lanes.

``--lane-events`` measures the shared step with what a driver needs, on a design that
spreads the lanes: ``shared_steps_lane_events`` steps the chunk as one system with one
step size, each lane stopping at its own event (its stop residual root-found on its
interpolant of the step that crossed it, then its rates held at zero), its saved points
interpolated after the loop (:func:`_shared_steps_lane_events`). It runs against the
driver's ``vmap`` on lanes that differ in M alone, and on lanes spread in M, e0 and
their stop strain (:data:`SPREAD`); it also counts the steps a sample of the spread
lanes takes each by itself. Under ``vmap`` a chunk's loop runs as many iterations as its
slowest lane needs; with one step size for all, as the envelope of every lane's step
sizes needs, which is more where the lanes differ.

``--refill`` runs :func:`_lane_refill`: lanes that keep their own step sizes and, when
one finishes its row, take the next row of the design, so that a design costs its rows'
total steps instead of each chunk's slowest row's; against the driver's ``vmap`` over
the same rows in chunks of the same size.
"""

from __future__ import annotations

import argparse
import json
import time

T_END = 200.0  # eps1 = 0.2 at deps1/dt = 1e-3
#: the time limit of a lane with an event of its own (every stop is before it)
T_LIMIT = 2 * T_END
EVENT_TOL = 1e-12  # the driver's default Options.event_tol
N_SAVE = 101


def _best_alternating(calls, repeats):
    """The best seconds of each call, the calls taking turns (the machine's speed drifts
    by up to 2x within minutes, so only calls timed side by side compare)."""
    import jax

    best = {name: float("inf") for name in calls}
    for _ in range(repeats):
        for name, f in calls.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f())
            best[name] = min(best[name], time.perf_counter() - t0)
    return best


def _worst_lane_rms(err, lanes_last=False):
    """The largest over the lanes of each lane's RMS error (a chunk stepped as one system:
    the worst lane steers the step); the lanes on each leaf's first axis, or its last."""
    import jax
    import jax.numpy as jnp

    leaves = [jnp.moveaxis(a, -1, 0) if lanes_last else a for a in jax.tree_util.tree_leaves(err)]
    sq = sum(jnp.sum(a.reshape(a.shape[0], -1) ** 2, axis=1) for a in leaves)
    size = sum(a.reshape(a.shape[0], -1).shape[1] for a in leaves)
    return jnp.sqrt(jnp.max(sq / size))


def _lanes_where(mask, new, old):
    """``new`` where a lane's ``mask`` holds, else ``old`` (trees with the lanes first)."""
    import jax
    import jax.numpy as jnp

    return jax.tree_util.tree_map(lambda u, v: jnp.where(mask.reshape(mask.shape + (1,) * (u.ndim - 1)), u, v),
                                  new, old)


def _setup():
    import jax.numpy as jnp

    import granjax as gj
    from granjax.driver._phase import _rhs, make_phase
    from granjax.sweep._sweep import FIRST_PASS_STEPS

    law = gj.EvesqueIsotropic()
    P = law.default_params()
    stage = gj.drained_triaxial(1e-3, "eps1 >= 0.2")
    prog = gj.program(stage)
    s0 = gj.initial_state(p=100.0, e=0.72)
    opts = gj.Options(rtol=1e-6, atol=1e-8, n_save=N_SAVE, max_steps=FIRST_PASS_STEPS)
    sigma0, v0 = jnp.asarray(s0.sigma, float), jnp.asarray(s0.v, float)
    driver_stage = prog.structural().stages[0]

    def lane_start(M):
        """One lane's phase (its rows reduced at its initial state) and initial state."""
        params = dict(P, M=M)
        y = (sigma0, jnp.zeros(3), v0, law.init_internal(params, sigma0, v0))
        phase = make_phase(law, params, driver_stage, stage.S, stage.E, y, 0.0, sigma0[2],
                           jnp.asarray(False), False, reference=False)
        return phase, y

    def lane_rhs(t, y, phase, M):
        return _rhs(law, dict(P, M=M))(t, (y, jnp.zeros(1)), phase)[0]

    return law, P, prog, s0, opts, lane_start, lane_rhs, FIRST_PASS_STEPS


def _shared_steps(lane_start, lane_rhs, Ms, minor):
    """The chunk as one system: ``diffeqsolve`` over every lane at once, one step size."""
    import diffrax as dfx
    import jax
    import jax.numpy as jnp

    axis = -1 if minor else 0
    phases, y0 = jax.vmap(lane_start)(Ms)
    if minor:
        y0 = jax.tree_util.tree_map(lambda a: jnp.moveaxis(a, 0, -1), y0)
    rhs = jax.vmap(lane_rhs, in_axes=(None, axis, 0, 0), out_axes=axis)

    sol = dfx.diffeqsolve(
        dfx.ODETerm(lambda t, y, args: rhs(t, y, phases, Ms)), dfx.Tsit5(), 0.0, T_END, None, y0,
        saveat=dfx.SaveAt(ts=jnp.linspace(0.0, T_END, N_SAVE)),
        stepsize_controller=dfx.PIDController(rtol=1e-6, atol=1e-8,
                                              norm=lambda e: _worst_lane_rms(e, lanes_last=minor)),
        max_steps=4096, throw=False, adjoint=dfx.ForwardMode())
    sigma = sol.ys[0]  # (saved, 3, lanes) or (saved, lanes, 3)
    q = sigma[:, 0] - sigma[:, 2] if minor else sigma[..., 0] - sigma[..., 2]
    return q.T, sol.stats["num_steps"]


def _lane_steps(lane_start, lane_rhs, Ms, budget):
    """Our loop around diffrax's step and step-size control, a step size per lane, the
    lanes on the last axis; saved points interpolated from each lane's steps after it."""
    import diffrax as dfx
    import jax
    import jax.numpy as jnp

    n = Ms.shape[0]
    lanes = jnp.arange(n)
    solver = dfx.Tsit5()
    control = dfx.PIDController(rtol=1e-6, atol=1e-8)
    phases, y0 = jax.vmap(lane_start)(Ms)
    y0 = jax.tree_util.tree_map(lambda a: jnp.moveaxis(a, 0, -1), y0)
    args = (phases, Ms)
    term = dfx.ODETerm(lambda t, y, a: lane_rhs(t, y, a[0], a[1]))
    solver_state = jax.vmap(lambda y, a: solver.init(term, 0.0, T_END, y, a), in_axes=(-1, 0), out_axes=-1)(y0, args)
    t_next, control_state = jax.vmap(
        lambda y, a: control.init(term, 0.0, T_END, y, None, a, solver.func, 5), in_axes=(-1, 0))(y0, args)

    def lane_step(t0, t1, y, a, ss, cs):
        y1, y_error, dense, ss1, _ = solver.step(term, t0, t1, y, a, ss, False)
        keep, t0_next, t1_next, _, cs1, _ = control.adapt_step_size(t0, t1, y, y1, a, y_error, 5, cs)
        return y1, dense, ss1, keep, t0_next, jnp.minimum(t1_next, T_END), cs1

    step = jax.vmap(lane_step, in_axes=(0, 0, -1, 0, -1, 0), out_axes=(-1, -1, -1, 0, 0, 0, 0))
    dense_struct = jax.eval_shape(lambda: step(jnp.zeros(n), t_next, y0, args, solver_state, control_state)[1])
    # one slot per accepted step, and a last one that rejected steps write to
    dense_buf = jax.tree_util.tree_map(lambda s: jnp.zeros((budget + 1,) + s.shape, s.dtype), dense_struct)
    step_ends = jnp.full((budget + 2, n), jnp.inf).at[0].set(0.0)

    def where_lane(mask, new, old):
        return jax.tree_util.tree_map(
            lambda a, b: jnp.where(mask, a, b) if a.ndim and a.shape[-1] == n else a, new, old)

    def put(buf, value, slot):
        return buf.at[(slot,) + (slice(None),) * (value.ndim - 1) + (lanes,)].set(jnp.moveaxis(value, -1, 0))

    def body(c):
        t0, t1, y, ss, cs, buf, ends, n_acc, it = c
        live = t0 < T_END
        y1, dense, ss1, keep, t0_next, t1_next, cs1 = step(t0, t1, y, args, ss, cs)
        accept = keep & live
        slot = jnp.where(accept, n_acc, budget)
        buf = jax.tree_util.tree_map(lambda b, d: put(b, d, slot), buf, dense)
        ends = ends.at[jnp.where(accept, n_acc + 1, budget + 1), lanes].set(t1)
        y, ss = where_lane(accept, y1, y), where_lane(accept, ss1, ss)
        cs = jax.tree_util.tree_map(lambda a, b: jnp.where(live, a, b), cs1, cs)
        return (jnp.where(live & keep, t0_next, t0), jnp.where(live, t1_next, t1), y, ss, cs, buf, ends,
                n_acc + accept, it + 1)

    init = (jnp.zeros(n), t_next, y0, solver_state, control_state, dense_buf, step_ends, jnp.zeros(n, int), 0)
    *_, dense_buf, step_ends, n_acc, iterations = jax.lax.while_loop(
        lambda c: jnp.any(c[0] < T_END) & (c[-1] < budget), body, init)
    grid = jnp.linspace(0.0, T_END, N_SAVE)

    def saved(ends, buf, count):
        k = jnp.clip(jnp.searchsorted(ends[1:budget + 1], grid, side="left"), 0, count - 1)

        def at(i, s):
            coeffs = jax.tree_util.tree_map(lambda b: b[i], buf)
            return solver.interpolation_cls(t0=ends[i], t1=ends[i + 1], **coeffs).evaluate(s)

        return jax.vmap(at)(k, grid)

    sigma = jax.vmap(saved, in_axes=(1, -1, 0))(step_ends, dense_buf, n_acc)[0]  # (lanes, saved, 3)
    return sigma[..., 0] - sigma[..., 2], iterations


#: how the lanes of :func:`run_lane_events` spread: M, the initial void ratio and the
#: stop strain, each drawn uniformly from its range
SPREAD = {"M": (1.5, 2.5), "e0": (0.65, 0.95), "eps1_stop": (0.05, 0.2)}


def _spread_lanes(lanes, seed=0):
    import numpy as np

    rng = np.random.default_rng(seed)
    return {k: rng.uniform(lo, hi, lanes) for k, (lo, hi) in SPREAD.items()}


def _lane_event_setup():
    """A lane of :func:`run_lane_events`: its phase (its stop strain in its stage), its
    initial state, the driver's right-hand side and the stop condition's residual."""
    import equinox as eqx
    import jax.numpy as jnp

    import granjax as gj
    from granjax.driver._phase import _rhs, make_phase, stop_residual

    law, P, prog, _, opts, _, _, budget = _setup()
    driver_stage = prog.structural().stages[0]
    stage = gj.drained_triaxial(1e-3, "eps1 >= 0.2")

    def lane_start(M, e0, stop):
        params = dict(P, M=M)
        s0 = gj.initial_state(p=100.0, e=e0)
        sigma0, v0 = jnp.asarray(s0.sigma, float), jnp.asarray(s0.v, float)
        y = (sigma0, jnp.zeros(3), v0, law.init_internal(params, sigma0, v0))
        st = eqx.tree_at(lambda s: s.until.value, driver_stage, stop)
        phase = make_phase(law, params, st, stage.S, stage.E, y, 0.0, sigma0[2], jnp.asarray(False), False,
                           reference=False)
        return phase, y

    def lane_rhs(t, y, phase, M):
        return _rhs(law, dict(P, M=M))(t, (y, jnp.zeros(1)), phase)[0]

    def lane_stop(t, y, phase):
        return stop_residual(phase.stage, y, t, phase.u_ref)

    def driver(M, e0, stop):
        program = eqx.tree_at(lambda p: p.stages[0].until.value, prog, stop)
        return gj.simulate(law, dict(P, M=M), program, gj.initial_state(p=100.0, e=e0), opts).q

    return lane_start, lane_rhs, lane_stop, driver, budget


def _event_times(f, lo, hi, f_lo, f_hi, active, iterations=60):
    """Illinois regula falsi on every lane at once: the root of ``f`` (lanes' times to
    their residuals) in each active lane's bracket ``[lo, hi]``, where ``f_lo`` and
    ``f_hi`` differ in sign, to the driver's event tolerance; an inactive lane returns
    ``hi``."""
    import jax
    import jax.numpy as jnp

    def secant(lo, hi, flo, fhi):
        return jnp.clip(lo - flo * (hi - lo) / jnp.where(fhi != flo, fhi - flo, 1.0), lo, hi)

    def body(c):
        lo, hi, flo, fhi, side, k = c
        s = secant(lo, hi, flo, fhi)
        fs = f(s)
        left = jnp.sign(fs) == jnp.sign(fhi)  # the root lies in [lo, s]
        flo_kept = jnp.where(left & (side == 1), 0.5 * flo, flo)
        fhi_kept = jnp.where(~left & (side == -1), 0.5 * fhi, fhi)
        return (jnp.where(left, lo, s), jnp.where(left, s, hi), jnp.where(left, flo_kept, fs),
                jnp.where(left, fs, fhi_kept), jnp.where(left, 1, -1), k + 1)

    def going(c):
        lo, hi, flo, fhi, _, k = c
        wide = active & (hi - lo > EVENT_TOL * jnp.maximum(1.0, jnp.abs(hi))) & (flo != 0) & (fhi != 0)
        return jnp.any(wide) & (k < iterations)

    lo, hi, flo, fhi, _, _ = jax.lax.while_loop(going, body, (lo, hi, f_lo, f_hi, jnp.zeros(lo.shape, int), 0))
    return jnp.where(active, jnp.where(flo == 0, lo, secant(lo, hi, flo, fhi)), hi)


def _shared_steps_lane_events(lane_start, lane_rhs, lane_stop, lanes, budget, root_iterations=60):
    """The chunk as one system stepped by diffrax's ``Tsit5.step`` and
    ``PIDController.adapt_step_size`` with one step size (the worst live lane's error
    steers it), each lane stopping at its own event: after an accepted step in which a
    lane's stop residual changed sign, regula falsi (Illinois) on that lane's interpolant
    of the step finds its event time; the lane's state is set there and its rates are
    zero from then on (frozen). The loop ends when no lane is live. Each lane's saved
    points are interpolated after the loop from the shared steps' coefficients, on its own
    ``[0, t_event]``, as the driver does."""
    import diffrax as dfx
    import jax
    import jax.numpy as jnp

    n = lanes["M"].shape[0]
    phases, y0 = jax.vmap(lane_start)(lanes["M"], lanes["e0"], lanes["eps1_stop"])
    M = lanes["M"]
    solver = dfx.Tsit5()

    def mask(live, tree):
        return jax.tree_util.tree_map(lambda a: a * live.reshape((n,) + (1,) * (a.ndim - 1)), tree)

    def rhs(t, y, live):
        return mask(live, jax.vmap(lane_rhs, in_axes=(None, 0, 0, 0))(t, y, phases, M))

    term = dfx.ODETerm(rhs)
    control = dfx.PIDController(rtol=1e-6, atol=1e-8, norm=_worst_lane_rms)
    live0 = jnp.ones(n)
    stop_all = jax.vmap(lane_stop, in_axes=(None, 0, 0))
    ss0 = solver.init(term, 0.0, T_LIMIT, y0, live0)
    t_next, cs0 = control.init(term, 0.0, T_LIMIT, y0, None, live0, solver.func, 5)
    dense_struct = jax.eval_shape(lambda: solver.step(term, 0.0, t_next, y0, live0, ss0, False)[2])
    dense_buf = jax.tree_util.tree_map(lambda s: jnp.zeros((budget,) + s.shape, s.dtype), dense_struct)
    ends = jnp.full((budget + 1,), jnp.inf).at[0].set(0.0)

    def lane_of(dense, i, lead=0):
        """Lane ``i``'s coefficients (Tsit5's ``k`` holds the stages first, then the lanes;
        ``lead``: the leading axes before them, the steps' of a buffer)."""
        take = lambda a, axis: jnp.take(a, i, axis=lead + axis)  # noqa: E731
        return {key: jax.tree_util.tree_map(lambda a, key=key: take(a, 1 if key == "k" else 0), value)
                for key, value in dense.items()}

    def lane_interp(t0, t1, dense, i, s):
        return solver.interpolation_cls(t0=t0, t1=t1, **lane_of(dense, i)).evaluate(s)

    def locate(t0, t1, dense, g0, g1, crossed):
        """Each crossed lane's event time in ``[t0, t1]``, and its state there."""
        idx = jnp.arange(n)
        states = lambda s: jax.vmap(lambda i, si: lane_interp(t0, t1, dense, i, si))(idx, s)  # noqa: E731
        s = _event_times(lambda s: jax.vmap(lane_stop)(s, states(s), phases), jnp.full(n, t0), jnp.full(n, t1), g0,
                         g1, crossed, root_iterations)
        return s, states(s)

    def body(c):
        t0, t1, y, ss, cs, live, g0, t_end, buf, ends, n_acc, it = c
        y1, y_err, dense, ss1, _ = solver.step(term, t0, t1, y, live, ss, False)
        keep, t0_next, t1_next, _, cs1, _ = control.adapt_step_size(t0, t1, y, y1, live, y_err, 5, cs)
        g1 = stop_all(t1, y1, phases)
        crossed = keep & (live > 0) & (jnp.sign(g1) != jnp.sign(g0))
        s_ev, y_ev = jax.lax.cond(jnp.any(crossed), lambda: locate(t0, t1, dense, g0, g1, crossed),
                                  lambda: (jnp.full(n, t1), y1))
        y_new = _lanes_where(crossed, y_ev, y1)
        live_new = jnp.where(crossed, 0.0, live)
        flag, k1 = ss1
        ss_new = (flag, mask(live_new, k1))
        # written in place whatever the step's fate: a rejected step's slot is the next
        # step's (a conditional write would copy the whole buffer)
        slot = jnp.minimum(n_acc, budget - 1)
        buf = jax.tree_util.tree_map(lambda b, d: b.at[slot].set(d), buf, dense)
        ends = ends.at[slot + 1].set(jnp.where(keep, t1, jnp.inf))
        take = lambda a, b: jax.tree_util.tree_map(lambda u, v: jnp.where(keep, u, v), a, b)  # noqa: E731
        return (jnp.where(keep, t0_next, t0), jnp.minimum(t1_next, T_LIMIT), take(y_new, y), take(ss_new, ss), cs1,
                jnp.where(keep, live_new, live), jnp.where(keep, g1, g0), jnp.where(crossed, s_ev, t_end), buf, ends,
                n_acc + keep, it + 1)

    g0 = stop_all(0.0, y0, phases)
    init = (jnp.asarray(0.0), t_next, y0, ss0, cs0, live0, g0, jnp.full(n, jnp.inf), dense_buf, ends,
            jnp.asarray(0), jnp.asarray(0))
    out = jax.lax.while_loop(lambda c: jnp.any(c[5] > 0) & (c[10] < budget) & (c[0] < T_LIMIT), body, init)
    dense_buf, ends, n_acc = out[8], out[9], out[10]
    t_end = jnp.where(jnp.isfinite(out[7]), out[7], out[0])  # a lane without its event: where the loop ended

    def saved(i, te):
        grid = te * jnp.linspace(0.0, 1.0, N_SAVE)
        k = jnp.clip(jnp.searchsorted(ends[1:], grid, side="left"), 0, n_acc - 1)
        steps = lane_of(dense_buf, i, lead=1)  # this lane's coefficients of every step

        def one(kk, s):
            coeffs = jax.tree_util.tree_map(lambda b: b[kk], steps)
            return solver.interpolation_cls(t0=ends[kk], t1=ends[kk + 1], **coeffs).evaluate(s)

        return jax.vmap(one)(k, grid)

    sigma = jax.vmap(saved)(jnp.arange(n), t_end)[0]  # (lanes, saved, 3)
    return sigma[..., 0] - sigma[..., 2], n_acc


def _lane_refill(lane_start, lane_rhs, lane_stop, rows, slots, budget, root_iterations=60, refill_share=0.125):
    """``slots`` lanes work through the design ``rows`` (a dict of equal-length arrays):
    each lane takes its own steps (diffrax's ``Tsit5.step`` and
    ``PIDController.adapt_step_size``, vmapped), finds its stop event on its interpolant
    of the step that crossed it (Illinois regula falsi), writes that row's saved points
    from its own steps' coefficients, and takes the next row not yet started. The loop
    ends when every row is done, so a chunk costs its rows' total steps, not its slowest
    row's times the lanes. A lane that stopped waits until ``refill_share`` of the lanes
    have (event times, saved points and fresh starts are computed for every lane at
    once, so they are batched). Returns q ``(rows, N_SAVE)`` and the loop's iterations."""
    import diffrax as dfx
    import jax
    import jax.numpy as jnp

    n_rows = rows["M"].shape[0]
    solver = dfx.Tsit5()
    control = dfx.PIDController(rtol=1e-6, atol=1e-8)
    term = dfx.ODETerm(lambda t, y, a: lane_rhs(t, y, a[0], a[1]))

    def start(r):
        """A lane's start on row ``r`` (clipped: a lane past the last row keeps the last)."""
        r = jnp.minimum(r, n_rows - 1)
        M, e0, stop = rows["M"][r], rows["e0"][r], rows["eps1_stop"][r]
        phase, y = lane_start(M, e0, stop)
        a = (phase, M)
        ss = solver.init(term, 0.0, T_LIMIT, y, a)
        dt, cs = control.init(term, 0.0, T_LIMIT, y, None, a, solver.func, 5)
        return a, y, ss, cs, dt, lane_stop(0.0, y, phase)

    def lane_step(t0, t1, y, a, ss, cs):
        y1, y_err, dense, ss1, _ = solver.step(term, t0, t1, y, a, ss, False)
        keep, t0_next, t1_next, _, cs1, _ = control.adapt_step_size(t0, t1, y, y1, a, y_err, 5, cs)
        return y1, dense, ss1, keep, t0_next, jnp.minimum(t1_next, T_LIMIT), cs1, lane_stop(t1, y1, a[0])

    def interp(t0, t1, dense, s):
        return solver.interpolation_cls(t0=t0, t1=t1, **dense).evaluate(s)

    def saved(buf, ends, n_acc, t_end):
        grid = t_end * jnp.linspace(0.0, 1.0, N_SAVE)
        k = jnp.clip(jnp.searchsorted(ends[1:], grid, side="left"), 0, jnp.maximum(n_acc - 1, 0))
        sig = jax.vmap(lambda kk, s: interp(ends[kk], ends[kk + 1], jax.tree_util.tree_map(lambda b: b[kk], buf),
                                             s)[0])(k, grid)
        return sig[:, 0] - sig[:, 2]

    a, y, ss, cs, dt, g = jax.vmap(start)(jnp.arange(slots))
    dense_struct = jax.eval_shape(lambda: jax.vmap(lane_step)(jnp.zeros(slots), dt, y, a, ss, cs)[1])
    buf = jax.tree_util.tree_map(lambda d: jnp.zeros((d.shape[0], budget) + d.shape[1:], d.dtype), dense_struct)
    ends = jnp.full((slots, budget + 1), jnp.inf).at[:, 0].set(0.0)
    q_out = jnp.full((n_rows + 1, N_SAVE), jnp.nan)  # the last row: where idle lanes write
    row = jnp.arange(slots)
    lanes = jnp.arange(slots)
    live = row < n_rows

    def body(c):
        t0, t1, y, a, ss, cs, g0, buf, ends, n_acc, row, live, wait, next_row, q_out, it = c
        y1, dense, ss1, keep, t0n, t1n, cs1, g1 = jax.vmap(lane_step)(t0, t1, y, a, ss, cs)
        keep = keep & live
        slot = jnp.minimum(n_acc, budget - 1)
        buf = jax.tree_util.tree_map(lambda b, d: b.at[lanes, slot].set(d), buf, dense)
        ends = ends.at[lanes, slot + 1].set(jnp.where(keep, t1, jnp.inf))
        n_acc = n_acc + keep
        crossed = keep & (jnp.sign(g1) != jnp.sign(g0))
        ran_out = keep & ~crossed & (n_acc >= budget)
        # a lane that crossed keeps its crossing step's two residuals and waits: the
        # waiting lanes finish together (``refill_share`` of the lanes at a time)
        g_pair = jnp.where(crossed[:, None], jnp.stack([g0, g1], 1), jnp.stack([g0, g0], 1))
        wait = jnp.where(crossed, 1, jnp.where(ran_out, 2, wait))
        live = live & ~crossed & ~ran_out
        y, ss, g0 = _lanes_where(keep, y1, y), _lanes_where(keep, ss1, ss), jnp.where(keep, g1, g0)
        t0, t1, cs = jnp.where(keep, t0n, t0), jnp.where(live, t1n, t1), _lanes_where(live, cs1, cs)
        return (t0, t1, y, a, ss, cs, g0, buf, ends, n_acc, row, live, wait, next_row, q_out, it + 1), g_pair

    def finish(state, pairs):
        """The waiting lanes' rows: their event times and saved points; then each such
        lane takes the next row."""
        t0, t1, y, a, ss, cs, g0, buf, ends, n_acc, row, live, wait, next_row, q_out, it = state
        done = wait > 0
        crossed = wait == 1
        last = jnp.maximum(n_acc - 1, 0)  # the crossing step's slot
        lo, hi = ends[lanes, last], ends[lanes, last + 1]
        step = jax.tree_util.tree_map(lambda b: b[lanes, last], buf)
        at = jax.vmap(lambda t0_, t1_, d, s_, a_: lane_stop(s_, interp(t0_, t1_, d, s_), a_[0]))  # noqa: E731
        t_ev = _event_times(lambda s_: at(lo, hi, step, s_, a), lo, jnp.where(crossed, hi, lo + 1.0), pairs[:, 0],
                            pairs[:, 1], crossed, root_iterations)
        qs = jax.vmap(saved)(buf, ends, n_acc, jnp.where(crossed, t_ev, t0))
        q_out = q_out.at[jnp.where(done, row, n_rows)].set(jnp.where((wait == 2)[:, None], jnp.nan, qs))
        rank = jnp.cumsum(done) - 1
        new_row = jnp.where(done, next_row + rank, row)
        fresh = done & (new_row < n_rows)
        a2, y2, ss2, cs2, dt2, g2 = jax.vmap(start)(new_row)
        a, y, ss, cs = (_lanes_where(fresh, a2, a), _lanes_where(fresh, y2, y), _lanes_where(fresh, ss2, ss),
                        _lanes_where(fresh, cs2, cs))
        t0, t1, g0 = jnp.where(fresh, 0.0, t0), jnp.where(fresh, dt2, t1), jnp.where(fresh, g2, g0)
        n_acc = jnp.where(fresh, 0, n_acc)
        ends = jnp.where(fresh[:, None], jnp.full_like(ends, jnp.inf).at[:, 0].set(0.0), ends)
        live = live | fresh
        return (t0, t1, y, a, ss, cs, g0, buf, ends, n_acc, new_row, live, jnp.zeros_like(wait),
                next_row + jnp.sum(done), q_out, it)

    def outer(c):
        state, pairs = c
        state, new_pairs = body(state)
        wait = state[12]
        pairs = jnp.where((new_pairs[:, 0] != new_pairs[:, 1])[:, None], new_pairs, pairs)
        n_wait = jnp.sum(wait > 0)
        go = (n_wait >= max(1, int(slots * refill_share))) | (~jnp.any(state[11]) & (n_wait > 0))
        state = jax.lax.cond(go, finish, lambda st, pr: st, state, pairs)
        return state, pairs

    init = (jnp.zeros(slots), dt, y, a, ss, cs, g, buf, ends, jnp.zeros(slots, int), row, live,
            jnp.zeros(slots, int), jnp.asarray(slots), q_out, jnp.asarray(0))
    (out, _) = jax.lax.while_loop(lambda c: (jnp.any(c[0][11]) | jnp.any(c[0][12] > 0)) & (c[0][-1] < 100 * budget),
                                  outer, (init, jnp.zeros((slots, 2))))
    return out[14][:n_rows], out[-1]


def run_lane_events(lanes=2000, repeats=7, seed=0, alone=100):
    """The driver's ``vmap`` against :func:`_shared_steps_lane_events` on two designs:
    lanes that differ in M alone (all at e0 = 0.72 to eps1 = 0.2), and lanes spread in
    M, e0 and their stop strain (:data:`SPREAD`), which stop at their own times. Also
    the steps each of ``alone`` spread lanes takes by itself (the shared engine on one
    lane): a chunk's loop runs as many iterations as its slowest lane needs under
    ``vmap``, and as the envelope of every lane's step sizes needs with a shared step."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import granjax as gj

    gj.configure_runtime(compilation_cache=False, exports=False)
    lane_start, lane_rhs, lane_stop, driver, budget = _lane_event_setup()
    spread = {k: jnp.asarray(v) for k, v in _spread_lanes(lanes, seed).items()}
    designs = {"M_only": {"M": jnp.linspace(*SPREAD["M"], lanes), "e0": jnp.full(lanes, 0.72),
                          "eps1_stop": jnp.full(lanes, 0.2)},
               "spread": spread}
    engine = lambda xs: _shared_steps_lane_events(lane_start, lane_rhs, lane_stop, xs, budget)  # noqa: E731
    ways = {"driver_vmap": jax.jit(lambda xs: jax.vmap(driver)(xs["M"], xs["e0"], xs["eps1_stop"])).lower(spread).compile(),
            "shared_steps_lane_events": jax.jit(engine).lower(spread).compile()}
    from benchmarks.__main__ import machine

    out = {"lanes": lanes, "ranges": SPREAD, "machine": machine()}
    for name, xs in designs.items():
        q_ref = np.asarray(ways["driver_vmap"](xs))
        seconds = _best_alternating({w: (lambda f=f: f(xs)) for w, f in ways.items()}, repeats)
        q, steps = ways["shared_steps_lane_events"](xs)
        out[name] = {"driver_vmap_per_lane_us": seconds["driver_vmap"] / lanes * 1e6,
                     "shared_per_lane_us": seconds["shared_steps_lane_events"] / lanes * 1e6,
                     "shared_speedup_vs_driver_vmap": seconds["driver_vmap"] / seconds["shared_steps_lane_events"],
                     "shared_steps": int(steps),
                     "max_rel_diff_q": float(np.max(np.abs(np.asarray(q) - q_ref)) / np.max(np.abs(q_ref)))}
    one = jax.jit(engine).lower({k: v[:1] for k, v in spread.items()}).compile()
    pick = np.linspace(0, lanes - 1, min(alone, lanes)).astype(int)
    by_itself = np.array([int(one({k: v[i:i + 1] for k, v in spread.items()})[1]) for i in pick])
    out["spread"].update(steps_alone_mean=float(by_itself.mean()), steps_alone_max=int(by_itself.max()),
                         steps_alone_lanes=int(pick.size))
    return out


def run_refill(slots=1000, rows=4000, repeats=4, share=0.25, seed=0):
    """:func:`_lane_refill` with ``slots`` lanes on ``rows`` spread rows (:data:`SPREAD`)
    against the driver's ``vmap`` over the same rows in chunks of ``slots``."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import granjax as gj

    gj.configure_runtime(compilation_cache=False, exports=False)
    lane_start, lane_rhs, lane_stop, driver, budget = _lane_event_setup()
    xs = {k: jnp.asarray(v) for k, v in _spread_lanes(rows, seed).items()}
    refill = jax.jit(lambda x: _lane_refill(lane_start, lane_rhs, lane_stop, x, slots, budget,
                                            refill_share=share)).lower(xs).compile()
    chunk = jax.jit(lambda x: jax.vmap(driver)(x["M"], x["e0"], x["eps1_stop"])).lower(
        {k: v[:slots] for k, v in xs.items()}).compile()

    def driver_rows():
        return [chunk({k: v[i:i + slots] for k, v in xs.items()}) for i in range(0, rows, slots)]

    q, iterations = refill(xs)
    q_ref = np.concatenate([np.asarray(a) for a in driver_rows()])
    seconds = _best_alternating({"driver_vmap": driver_rows, "lane_refill": lambda: refill(xs)}, repeats)
    from benchmarks.__main__ import machine

    return {"slots": slots, "rows": rows, "refill_share": share, "ranges": SPREAD, "machine": machine(),
            "driver_vmap_per_row_us": seconds["driver_vmap"] / rows * 1e6,
            "lane_refill_per_row_us": seconds["lane_refill"] / rows * 1e6,
            "refill_speedup_vs_driver_vmap": seconds["driver_vmap"] / seconds["lane_refill"],
            "refill_iterations": int(iterations),
            "max_rel_diff_q": float(np.max(np.abs(np.asarray(q) - q_ref)) / np.max(np.abs(q_ref)))}


def run(lanes=2000, repeats=7):
    import jax
    import jax.numpy as jnp
    import numpy as np

    import granjax as gj

    gj.configure_runtime(compilation_cache=False, exports=False)
    law, P, prog, s0, opts, lane_start, lane_rhs, budget = _setup()
    Ms = jnp.linspace(1.5, 2.5, lanes)
    ways = {
        # (steps: -1, the driver's are per lane and not returned)
        "driver_vmap": lambda Ms: (jax.vmap(lambda M: gj.simulate(law, dict(P, M=M), prog, s0, opts).q)(Ms),
                                   jnp.asarray(-1)),
        "lane_steps_batch_minor": lambda Ms: _lane_steps(lane_start, lane_rhs, Ms, budget),
        "shared_steps_batch_minor": lambda Ms: _shared_steps(lane_start, lane_rhs, Ms, minor=True),
        "shared_steps_batch_major": lambda Ms: _shared_steps(lane_start, lane_rhs, Ms, minor=False),
    }
    compiled = {name: jax.jit(f).lower(Ms).compile() for name, f in ways.items()}
    from benchmarks.__main__ import machine

    q_ref = np.asarray(compiled["driver_vmap"](Ms)[0])
    seconds = _best_alternating({name: (lambda f=f: f(Ms)) for name, f in compiled.items()}, repeats)
    out = {"lanes": lanes, "machine": machine()}
    for name, f in compiled.items():
        q, steps = f(Ms)
        out[name] = {"per_lane_us": seconds[name] / lanes * 1e6, "steps": int(steps),
                     "max_rel_diff_q": float(np.max(np.abs(np.asarray(q) - q_ref)) / np.max(np.abs(q_ref))),
                     "speedup_vs_driver_vmap": seconds["driver_vmap"] / seconds[name]}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks.batch_engines")
    ap.add_argument("--lanes", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--lane-events", dest="lane_events", action="store_true",
                    help="lanes spread in M, e0 and stop strain, each stopping at its own event")
    ap.add_argument("--refill", action="store_true",
                    help="lanes that take the next row when they finish (--lanes: the lanes; four times as many rows)")
    args = ap.parse_args(argv)
    if args.refill:
        print(json.dumps(run_refill(args.lanes, 4 * args.lanes, args.repeats)))
        return
    print(json.dumps((run_lane_events if args.lane_events else run)(args.lanes, args.repeats)))


if __name__ == "__main__":
    main()
