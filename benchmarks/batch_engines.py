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
"""

from __future__ import annotations

import argparse
import json
import time

T_END = 200.0  # eps1 = 0.2 at deps1/dt = 1e-3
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
    lane_axis_of_vectors = 0 if minor else -1

    def worst_lane_rms(err):
        leaves = jax.tree_util.tree_leaves(err)
        sq = sum(jnp.sum(a ** 2, axis=lane_axis_of_vectors) if a.ndim == 2 else a ** 2 for a in leaves)
        n = sum(a.shape[lane_axis_of_vectors] if a.ndim == 2 else 1 for a in leaves)
        return jnp.sqrt(jnp.max(sq / n))

    sol = dfx.diffeqsolve(
        dfx.ODETerm(lambda t, y, args: rhs(t, y, phases, Ms)), dfx.Tsit5(), 0.0, T_END, None, y0,
        saveat=dfx.SaveAt(ts=jnp.linspace(0.0, T_END, N_SAVE)),
        stepsize_controller=dfx.PIDController(rtol=1e-6, atol=1e-8, norm=worst_lane_rms),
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
    args = ap.parse_args(argv)
    print(json.dumps(run(args.lanes, args.repeats)))


if __name__ == "__main__":
    main()
