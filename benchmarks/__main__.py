"""``python -m benchmarks [--quick] [--kfs]``: granjax against scipy baselines, in one run.

Every figure is a ratio against a baseline timed in the same process on the same machine;
the machine (CPU, cores, JAX version, device) is recorded. Results: a printed table and
``benchmarks/results.json``. The numpy reference law is checked against granjax before
anything is timed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def _best(fn, repeat=5):
    return _alternating([fn], repeat)[0]


def _alternating(fns, repeat):
    """The best of ``repeat`` timed calls of each of ``fns``, taken in turns (ABCABC...):
    a machine whose speed drifts within minutes drifts for every contender alike."""
    times = [[] for _ in fns]
    for _ in range(repeat):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            times[i].append(time.perf_counter() - t0)
    return [min(t) for t in times]


#: Timed calls of each contender on one path or its derivative (a few milliseconds
#: each): best of this many, alternated, so that a busy minute of a shared machine moves
#: no ratio.
PATH_REPEATS = 40

#: How many of a batch's lanes scipy runs, drawn at random (seeded), for the batch's ratios.
SCIPY_LANES = 200


def machine():
    import jax

    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(), "jax": jax.__version__,
            "device": str(jax.devices()[0]), "platform": platform.platform()}


#: the entries of results.json that other tools write (``benchmarks.samplers``), kept
KEPT = ("samplers",)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks")
    ap.add_argument("--quick", action="store_true", help="smaller batches (within 5 minutes on 2 cores)")
    ap.add_argument("--kfs", action="store_true", help="also time the 16-test KFS calibration against scipy")
    ap.add_argument("--suite", action="store_true",
                    help="also run the test suite (README command 2) and count its XLA compilations")
    ap.add_argument("--laws-only", dest="laws_only", action="store_true",
                    help="only the zone law against the rate law (hypoplastic), merged into the output")
    ap.add_argument("-o", "--output", default=str(Path(__file__).parent / "results.json"))
    args = ap.parse_args(argv)
    if args.laws_only:
        import granjax as gj

        gj.configure_runtime(compilation_cache=False, exports=False, nan_checks=False)
        out = Path(args.output)
        res = json.loads(out.read_text()) if out.exists() else {"machine": machine()}
        res["laws"] = laws_benchmark()
        res["laws"]["machine"] = machine()
        out.write_text(json.dumps(res, indent=2))
        print(json.dumps(res["laws"], indent=2))
        return res

    import jax
    import jax.numpy as jnp

    import granjax as gj

    # the XLA flag the command line applies (granjax.configure_runtime), so that these
    # figures compare with the earlier sessions', when import granjax applied it
    gj.configure_runtime(compilation_cache=False, exports=False, nan_checks=False)

    from .numpy_ref import drained_path, oedometric_path, undrained_path

    res = {"machine": machine(), "quick": args.quick}
    law = gj.EvesqueIsotropic()
    P = law.default_params()
    opts = gj.Options(rtol=1e-6, atol=1e-8, n_save=101)
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.2"))
    p0, e0 = 100.0, 0.72

    # --- single path: check, then time --------------------------------------------------
    t0 = time.perf_counter()
    tr = gj.simulate(law, P, prog, gj.initial_state(p=p0, e=e0), opts)
    jax.block_until_ready(tr.sigma)
    compile_s = time.perf_counter() - t0
    c = tr.columns()
    ref = drained_path(P, p0, e0, t_eval=np.clip(c["t"], 0.0, 0.2 / 1e-3))
    q_ref = ref.y[0] - p0
    err = float(np.max(np.abs(q_ref - c["q"])) / np.max(np.abs(c["q"])))
    assert err < 1e-4, f"numpy reference disagrees with granjax: {err}"
    res["reference_max_rel_diff_q"] = err
    state = gj.initial_state(p=p0, e=e0)
    t_gj, t_rk45, t_lsoda = _alternating([lambda: jax.block_until_ready(gj.simulate(law, P, prog, state, opts).sigma),
                                          lambda: drained_path(P, p0, e0, method="RK45"),
                                          lambda: drained_path(P, p0, e0, method="LSODA")], PATH_REPEATS)
    res.update(single_path_s=t_gj, scipy_rk45_s=t_rk45, scipy_lsoda_s=t_lsoda, compile_s=compile_s,
               single_path_speedup_vs_scipy_rk45=t_rk45 / t_gj, single_path_speedup_vs_scipy_lsoda=t_lsoda / t_gj)

    # --- undrained (through the bifurcation) and oedometric paths ------------------------
    res["paths"] = {}
    for name, gprog, p_0, e_0, ref_fn, check in (
        ("undrained", gj.program(gj.undrained(1e-3, "eps1 >= 0.2")), 100.0, 0.8,
         lambda m: undrained_path(P, 100.0, 0.8, method=m), lambda c, r: (c["sig1"][-1], r[1].y[0][-1])),
        ("oedometric", gj.program(gj.oedometric(1.0, "sig1 >= 2000")), 20.0, 0.7,
         lambda m: oedometric_path(P, 20.0, 0.7, method=m), lambda c, r: (c["eps1"][-1], r.y[2][-1])),
    ):
        st0 = gj.initial_state(p=p_0, e=e_0)
        cols = gj.simulate(law, P, gprog, st0, opts).columns()
        a, b = check(cols, ref_fn("RK45"))
        assert abs(a - b) < 1e-4 * abs(b), f"numpy {name} reference disagrees with granjax: {a} vs {b}"
        tg, tr_, tl_ = _alternating([lambda: jax.block_until_ready(gj.simulate(law, P, gprog, st0, opts).sigma),
                                     lambda: ref_fn("RK45"), lambda: ref_fn("LSODA")], PATH_REPEATS)
        res["paths"][name] = {"granjax_s": tg, "scipy_rk45_s": tr_, "scipy_lsoda_s": tl_,
                              "speedup_vs_scipy_rk45": tr_ / tg, "speedup_vs_scipy_lsoda": tl_ / tg,
                              "reference_rel_diff": abs(a - b) / abs(b)}

    # --- batches: the sweep's chunked, vmapped evaluation, against scipy on its own lanes ------
    sizes = (100, 1000, 10_000) if args.quick else (100, 1000, 10_000, 100_000)
    bopts = gj.Options(rtol=1e-6, atol=1e-8, n_save=101, max_steps=4096)
    sweep = gj.make_sweep(law, P, prog, {"p": p0, "e": e0}, ["initial.e"], ["peak_eta"], bopts)
    rng = np.random.default_rng(0)
    batch = {}
    for n in sizes:
        xs = np.linspace(0.65, 0.95, n)[:, None]
        chunk = min(n, 2000)
        gj.evaluate_sweep(sweep, xs[:chunk], chunk=chunk)  # compile this chunk shape
        lanes = rng.choice(n, size=min(SCIPY_LANES, n), replace=False)

        def run_batch(xs=xs, chunk=chunk):
            _, status = gj.evaluate_sweep(sweep, xs, chunk=chunk)
            assert np.all(status == 0), f"batch of {len(xs)}: {np.sum(status != 0)} failed runs"

        def scipy_lanes(method, lanes=lanes, xs=xs):
            for i in lanes:
                drained_path(P, p0, float(xs[i, 0]), method=method)

        t, t_r, t_l = _alternating([run_batch, lambda: scipy_lanes("RK45"), lambda: scipy_lanes("LSODA")], 2)
        per_r, per_l = t_r / len(lanes), t_l / len(lanes)
        batch[str(n)] = {"total_s": t, "per_path_s": t / n, "chunk": chunk, "scipy_lanes": len(lanes),
                         "scipy_rk45_per_lane_s": per_r, "scipy_lsoda_per_lane_s": per_l,
                         "speedup_vs_scipy_rk45": per_r / (t / n), "speedup_vs_scipy_lsoda": per_l / (t / n)}
    res["batch"] = batch
    res["batch_1e4_per_path_speedup_vs_scipy"] = batch["10000"]["speedup_vs_scipy_rk45"]
    res["batch_1e4_per_path_speedup_vs_scipy_lsoda"] = batch["10000"]["speedup_vs_scipy_lsoda"]

    # --- gradients of a fitting loss ----------------------------------------------------
    names = ("M", "E_ref", "n", "Gamma", "lam", "k_p")
    q_data = jnp.asarray(c["q"])

    def loss(theta, options):
        params = dict(P, **{k: theta[i] for i, k in enumerate(names)})
        t_ = gj.simulate(law, params, prog, state, options)
        return jnp.sum((t_.q - q_data) ** 2)

    th = jnp.array([P[k] for k in names])
    fwd = jax.jit(lambda t_: loss(t_, opts))
    grd = jax.jit(jax.grad(lambda t_: loss(t_, opts)))
    fopts = gj.Options(rtol=1e-6, atol=1e-8, n_save=101, adjoint="forward")
    jfw = jax.jit(jax.jacfwd(lambda t_: loss(t_, fopts)))
    # the default adjoint ("auto": forward mode inside for these six parameters) and
    # diffrax's reverse mode, which was the default before it
    ropts = dataclasses.replace(opts, adjoint="reverse")
    grv = jax.jit(jax.grad(lambda t_: loss(t_, ropts)))
    for f in (fwd, grd, jfw, grv):
        jax.block_until_ready(f(th))
    t_f, t_g, t_j, t_r = _alternating([lambda f=f: jax.block_until_ready(f(th)) for f in (fwd, grd, jfw, grv)],
                                      PATH_REPEATS)
    res.update(forward_s=t_f, grad_s=t_g, jacfwd_s=t_j, grad_over_forward=t_g / t_f, jacfwd_over_forward=t_j / t_f,
               grad_reverse_s=t_r, grad_reverse_over_forward=t_r / t_f)

    # --- a single path's loops as one function each, against XLA's default (processes) --
    from .loops import measure as loops_measure

    res["one_function_loops"] = loops_measure()

    # --- a zone law against a rate law (hypoplastic: closed form, and Newton) -----------
    res["laws"] = laws_benchmark()

    # --- the commands: cold (empty compilation cache), then warm (cache filled) -----------
    res.update(cli_benchmark())

    # --- what a program costs before it runs (each in a fresh process) --------------------
    from .programs import grad_first_call, program_sizes

    first = grad_first_call()
    res["grad_first_call_s"] = first["grad_first_call_s"]
    res["grad_first_call"] = first
    res["programs"] = program_sizes()

    # --- peak memory of a reverse-mode gradient over a 10^4-step path ----------------------
    res["memory"] = memory_benchmark()

    if args.kfs:
        res["kfs_calibration"] = kfs_benchmark(args.quick)

    # what other tools of benchmarks/ wrote into the same file (``python -m
    # benchmarks.samplers``: ``samplers``) is theirs, and stays
    out = Path(args.output)
    earlier = json.loads(out.read_text()) if out.exists() else {}
    res.update({k: earlier[k] for k in KEPT if k in earlier})
    out.write_text(json.dumps(res, indent=2))
    print(f"machine: {res['machine']['cpu']} ({res['machine']['cores']} cores), jax {res['machine']['jax']}, "
          f"{res['machine']['device']}")
    rows = [
        ("single drained path to 20 % (after compile)", f"{t_gj * 1e3:.2f} ms", f"RK45 {t_rk45 * 1e3:.1f} ms",
         f"{t_rk45 / t_gj:.1f}x"),
        ("  vs LSODA", "", f"{t_lsoda * 1e3:.1f} ms", f"{t_lsoda / t_gj:.1f}x"),
    ] + [(f"{k} path (after compile)", f"{v['granjax_s'] * 1e3:.2f} ms", f"RK45 {v['scipy_rk45_s'] * 1e3:.1f} ms",
          f"{v['speedup_vs_scipy_rk45']:.1f}x") for k, v in res["paths"].items()] + [
        (f"batch {n} paths, per path (scipy: {b['scipy_lanes']} of its lanes)", f"{b['per_path_s'] * 1e6:.0f} us",
         f"RK45 {b['scipy_rk45_per_lane_s'] * 1e3:.1f} ms",
         f"{b['speedup_vs_scipy_rk45']:.1f}x / LSODA {b['speedup_vs_scipy_lsoda']:.1f}x")
        for n, b in batch.items()] + [
        ("grad peak memory, 1e4-step path (RSS over forward)",
         f"{res['memory'].get('grad_extra_MiB', float('nan')):.0f} MiB",
         f"fwd {res['memory'].get('forward_peak_MiB', float('nan')):.0f} MiB", ""),
        ("grad of a loss (6 params, adjoint auto) / forward", f"{t_g * 1e3:.1f} ms", f"fwd {t_f * 1e3:.1f} ms",
         f"{t_g / t_f:.2f}"),
        ("grad of a loss (6 params, adjoint reverse) / forward", f"{t_r * 1e3:.1f} ms", f"fwd {t_f * 1e3:.1f} ms",
         f"{t_r / t_f:.2f}"),
        ("jacfwd (6 params) / forward", f"{t_j * 1e3:.1f} ms", f"fwd {t_f * 1e3:.1f} ms", f"{t_j / t_f:.2f}"),
        ("first simulate (compile)", f"{compile_s:.1f} s", "", ""),
        ("granjax simulate CLI, cold (empty cache)", f"{res['simulate_cli_cold_s']:.1f} s", "", ""),
        ("granjax simulate CLI, warm (caches filled)", f"{res['simulate_cli_warm_s']:.1f} s", "", ""),
        ("  exported program only (GRANJAX_COMPILATION_CACHE=0)",
         f"{res['simulate_cli_warm_exported_only_s']:.1f} s", "", ""),
        ("granjax (demo calibration), cold", f"{res['demo_calibration_cold_s']:.1f} s", "", ""),
        ("granjax (demo calibration), warm", f"{res['demo_calibration_warm_s']:.1f} s", "", ""),
        ("granjax calibrate calibration/kfs.toml, cold", f"{res.get('kfs_calibration_cold_s', float('nan')):.1f} s",
         "", ""),
        ("granjax calibrate calibration/kfs.toml, warm", f"{res.get('kfs_calibration_warm_s', float('nan')):.1f} s",
         "", ""),
        ("first jax.grad, undrained loss (trace+compile)", f"{res['grad_first_call_s']:.1f} s",
         f"reverse {first['reverse_s']:.1f} s", f"configured {first['configured_s']:.1f} s"),
    ] + [(f"  program {p['program']}: trace / compile", f"{p['trace_s']:.1f} / {p['compile_s']:.1f} s",
          f"{p['hlo_ops']} HLO ops", "") for p in res["programs"]]
    if args.suite:
        res["test_suite"] = suite_benchmark()
        Path(args.output).write_text(json.dumps(res, indent=2))
        print(f"test suite: {res['test_suite']}")
    for r in rows:
        print(f"{r[0]:<45} {r[1]:>12} {r[2]:>16} {r[3]:>8}")
    if "kfs_calibration" in res:
        print(json.dumps(res["kfs_calibration"], indent=2))
    print(f"-> {args.output}")
    return res


def _newton_hypoplastic():
    """The hypoplastic law solved by the driver's Newton iteration (its closed form
    withheld): what every rate law ran before ``rate_form``."""
    from typing import ClassVar

    import granjax as gj

    class HypoplasticNewton(gj.Hypoplastic):
        name: ClassVar[str] = "hypoplastic_newton"

        def rate_form(self, prepared):
            return None

    return HypoplasticNewton()


def laws_benchmark(n_batch=1000):
    """The Evesque law (zones) and hypoplasticity (a rate law, its rows solved in closed
    form: ``rate_form``), and hypoplasticity solved by Newton's method at every
    right-hand side (the general rate law's way), side by side on the same drained path:
    compile, one path (the laws timed in turns), a vmapped batch over the initial void
    ratio, and grad / forward of a loss in the parameters. Also the Newton iterations a
    right-hand side takes (mean, max) along the path where Newton solves it."""
    import jax
    import jax.numpy as jnp

    import granjax as gj
    from granjax.laws._rate_solve import newton
    from granjax.laws._response import reduce_rows, zone_scale

    out = {}
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.2"))
    # n_save = 100: a program structure no other part of the run compiles, so that
    # compile_s is a compilation, not a cache hit
    opts = gj.Options(rtol=1e-6, atol=1e-8, n_save=100)
    laws = ((gj.EvesqueIsotropic(), 0.72, (0.65, 0.95)), (gj.Hypoplastic(), 0.80, (0.70, 1.0)),
            (_newton_hypoplastic(), 0.80, (0.70, 1.0)))
    singles = []
    for law, e0, es in laws:
        P = law.default_params()
        state = gj.initial_state(p=100.0, e=e0)
        t0 = time.perf_counter()
        jax.block_until_ready(gj.simulate(law, P, prog, state, opts).sigma)
        compile_s = time.perf_counter() - t0
        singles.append(lambda law=law, P=P, state=state: jax.block_until_ready(
            gj.simulate(law, P, prog, state, opts).sigma))
        sweep = gj.make_sweep(law, P, prog, {"p": 100.0, "e": e0}, ["initial.e"], ["peak_eta"], opts)
        xs = np.linspace(*es, n_batch)[:, None]
        gj.evaluate_sweep(sweep, xs, chunk=n_batch)
        t0 = time.perf_counter()
        _, status = gj.evaluate_sweep(sweep, xs, chunk=n_batch)
        per = (time.perf_counter() - t0) / n_batch
        assert np.all(status == 0), f"{law.name}: {np.sum(status != 0)} failed batch runs"
        q_data = jnp.asarray(gj.simulate(law, P, prog, state, opts).q)
        names = tuple(k for k in P if k not in ("p_ref",))[:5]

        def loss(theta, law=law, P=P, state=state, names=names, q_data=q_data):
            t_ = gj.simulate(law, dict(P, **dict(zip(names, theta))), prog, state, opts)
            return jnp.sum((t_.q - q_data) ** 2)

        th = jnp.array([float(P[k]) for k in names])
        fwd, grd = jax.jit(loss), jax.jit(jax.grad(loss))
        jax.block_until_ready(fwd(th)), jax.block_until_ready(grd(th))
        t_f, t_g = _alternating([lambda: jax.block_until_ready(fwd(th)), lambda: jax.block_until_ready(grd(th))],
                                PATH_REPEATS)
        out[law.name] = {"compile_s": compile_s, "batch_per_path_s": per,
                         "batch_size": n_batch, "grad_s": t_g, "forward_s": t_f, "grad_over_forward": t_g / t_f,
                         "grad_params": list(names)}
    for (law, _, _), t in zip(laws, _alternating(singles, PATH_REPEATS)):
        out[law.name]["single_path_s"] = t
    # Newton iterations per right-hand side along the hypoplastic path
    law = gj.Hypoplastic()
    P = law.default_params()
    cols = gj.simulate(law, P, prog, gj.initial_state(p=100.0, e=0.80), opts).columns()
    stage = prog.stages[0]
    iters = []
    for s1, s3, e, in zip(cols["sig1"], cols["sig3"], cols["e"]):
        sigma = jnp.array([s1, s3, s3])
        prepared = law.prepare(P, sigma, 1.0 + e, None)
        red = reduce_rows(stage.S, stage.E, zone_scale(jnp.eye(3), -law.tangent_of(prepared)))
        iters.append(int(newton(law, red, prepared, jnp.asarray(stage.rate(0.0)))[2]))
    out["hypoplastic_newton"]["newton_iterations_per_rhs"] = {"mean": float(np.mean(iters)), "max": int(np.max(iters))}
    out["hypoplastic"]["newton_iterations_per_rhs"] = {"mean": 0.0, "max": 0}  # the closed form
    out["rate_over_zone_single_path"] = out["hypoplastic"]["single_path_s"] / out["evesque"]["single_path_s"]
    out["rate_over_zone_batch_per_path"] = out["hypoplastic"]["batch_per_path_s"] / out["evesque"]["batch_per_path_s"]
    out["newton_over_closed_form_single_path"] = (out["hypoplastic_newton"]["single_path_s"]
                                                  / out["hypoplastic"]["single_path_s"])
    out["newton_over_closed_form_batch_per_path"] = (out["hypoplastic_newton"]["batch_per_path_s"]
                                                     / out["hypoplastic"]["batch_per_path_s"])
    return out


def _timed(cmd, env, cwd):
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, capture_output=True, cwd=cwd)
    return time.perf_counter() - t0


def cli_benchmark():
    """Wall time of whole commands, each in a fresh process: ``granjax simulate
    examples/drained_triaxial.toml`` and ``granjax`` (the demo calibration), first with
    an empty compilation cache (cold), then again with the cache the first run filled
    (warm)."""
    import tempfile

    root = Path(__file__).resolve().parents[1]
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, MPLBACKEND="Agg", GRANJAX_CACHE_DIR=str(Path(tmp) / "cache"))
        sim = [sys.executable, "-m", "granjax", "simulate", str(root / "examples" / "drained_triaxial.toml"),
               "-o", str(Path(tmp) / "out.csv")]
        out["simulate_cli_cold_s"] = _timed(sim, env, tmp)
        # warm: the exported program and the compilation cache read back (the default)
        out["simulate_cli_warm_s"] = _timed(sim, env, tmp)
        out["simulate_cli_warm_with_compilation_cache_s"] = out["simulate_cli_warm_s"]  # the earlier key
        exported = dict(env, GRANJAX_CACHE_DIR=str(Path(tmp) / "cache2"), GRANJAX_COMPILATION_CACHE="0")
        _timed(sim, exported, tmp)
        out["simulate_cli_warm_exported_only_s"] = _timed(sim, exported, tmp)
        demo = [sys.executable, "-m", "granjax", "-o", str(Path(tmp) / "demo")]
        out["demo_calibration_cold_s"] = _timed(demo, env, tmp)
        out["demo_calibration_warm_s"] = _timed(demo, env, tmp)
        # the KFS recipe (its MCC comparison included), cold: a cache folder of its own
        from granjax.calibration._labdata import kfs_dir

        if (kfs_dir() / "tests_meta.csv").exists():
            kfs = [sys.executable, "-m", "granjax", "calibrate", str(root / "calibration" / "kfs.toml"),
                   "-o", str(Path(tmp) / "kfs")]
            kenv = dict(env, GRANJAX_CACHE_DIR=str(Path(tmp) / "cache-kfs"), GRANJAX_KFS_DIR=str(kfs_dir().resolve()))
            out["kfs_calibration_cold_s"] = _timed(kfs, kenv, tmp)
            out["kfs_calibration_warm_s"] = _timed(kfs, kenv, tmp)
            out["kfs_calibration_loss"] = json.loads((Path(tmp) / "kfs" / "fit.json").read_text())["loss"]
        out["demo_calibration_loss"] = json.loads((Path(tmp) / "demo" / "fit.json").read_text())["loss"]
    out["simulate_cli_wall_s"] = out["simulate_cli_cold_s"]  # the earlier key
    return out


def suite_benchmark():
    """The README's test command, timed, with the XLA compilations of every worker
    counted (benchmarks/suite_profile.py writes them where GRANJAX_COUNT_COMPILES points)."""
    import tempfile

    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, MPLBACKEND="Agg", GRANJAX_COUNT_COMPILES=tmp, GRANJAX_CACHE_DIR=str(Path(tmp) / "cache"))
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "pytest", "-q"], env=env, cwd=root, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        counts = [int(p.read_text()) for p in Path(tmp).glob("compiles-*.txt")]
    return {"wall_s": wall, "xla_compilations": sum(counts), "workers": len(counts), "returncode": r.returncode,
            "summary": r.stdout.strip().splitlines()[-1] if r.stdout.strip() else ""}


_MEMORY_SCRIPT = """
import sys, jax, jax.numpy as jnp, numpy as np
import granjax as gj
gj.configure_runtime(compilation_cache=False, exports=False, nan_checks=False)
mode = sys.argv[1]
law = gj.EvesqueIsotropic(); P = law.default_params()
n = 10_000  # a time table with 10^4 knots: the step controller must stop at every one (jump_ts)
tt = jnp.linspace(0.0, 200.0, n)
stage = gj.rows(S=[[0, 1, 0], [0, 0, 1], [0, 0, 0]], E=[[0, 0, 0], [0, 0, 0], [1, 0, 0]], b=None,
                until="eps1 >= 0.199", table_t=tt, table_b=jnp.stack([0 * tt, 0 * tt, 1e-3 + 0 * tt], 1))
prog = gj.program(stage)
opts = gj.Options(rtol=1e-6, atol=1e-8, max_steps=12_000)
s0 = gj.initial_state(p=100.0, e=0.72)
def loss(M):
    return gj.simulate(law, dict(P, M=M), prog, s0, opts).final("q")
assert int(gj.simulate(law, P, prog, s0, opts).status[0]) == 0  # 10^4 knots within max_steps (both modes)
f = jax.jit(jax.grad(loss) if mode == "grad" else loss)
out = float(f(2.0))
hwm = [l for l in open("/proc/self/status") if l.startswith("VmHWM")][0].split()[1]  # kB, this image only
print(float(hwm) / 1024.0, out)
"""


def memory_benchmark():
    """Peak resident memory (VmHWM: ``ru_maxrss`` would carry the parent's peak across
    exec) of a forward run and of a reverse-mode ``grad`` over a path of 10^4 steps,
    each in its own process (diffrax's RecursiveCheckpointAdjoint)."""
    out = {}
    for mode in ("forward", "grad"):
        r = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT, mode], capture_output=True, text=True,
                           env=dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1])))
        if r.returncode != 0:
            return {"error": r.stderr[-2000:]}
        peak, value = r.stdout.split()[-2:]
        out[f"{mode}_peak_MiB"] = float(peak)
        out[f"{mode}_value"] = float(value)
    out["grad_extra_MiB"] = out["grad_peak_MiB"] - out["forward_peak_MiB"]
    out["steps"] = 10_000
    return out


def kfs_benchmark(quick):
    """The 16 KFS drained tests on one loss: granjax LM (exact jacfwd) vs scipy
    ``least_squares`` (finite-difference Jacobian) vs Nelder-Mead, all on the same jitted
    forward model."""
    import warnings

    import jax
    from scipy.optimize import least_squares, minimize

    import granjax as gj
    from granjax.calibration import _fit as cal
    from granjax.calibration._labdata import kfs_dir
    from granjax.calibration._labdata import read_kfs_dir

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tests = read_kfs_dir(kfs_dir() / "TMD")
    law = gj.EvesqueIsotropic()
    qw = {"epsv": 0.3}
    t0 = time.perf_counter()
    res = cal.fit(law, tests, n_points=30, quantity_weights=qw, log=None, evaluate_tests=False)
    t_gj = time.perf_counter() - t0
    base = dict(law.default_params())
    space = cal.Space(res.free, cal.fit_bounds(law))
    groups = cal.prepare_tests(tests, 30, quantity_weights=qw)
    r = jax.jit(cal.residual_fn(law, base, space, groups, cal.FIT_OPTIONS))
    th0 = np.asarray(space.to_theta(base))
    np.asarray(r(th0))
    out = {"granjax_lm_s_incl_compile": t_gj, "granjax_loss": res.loss, "n_tests": len(tests)}
    t0 = time.perf_counter()
    ls = least_squares(lambda t_: np.asarray(r(t_)), th0, jac="2-point", method="lm", max_nfev=400 if quick else 4000)
    out.update(scipy_least_squares_s=time.perf_counter() - t0, scipy_least_squares_loss=float(ls.cost * 2),
               scipy_least_squares_nfev=int(ls.nfev))
    t0 = time.perf_counter()
    nm = minimize(lambda t_: float(np.sum(np.asarray(r(t_)) ** 2)), th0, method="Nelder-Mead",
                  options={"maxfev": 300 if quick else 5000, "xatol": 1e-8, "fatol": 1e-12})
    out.update(nelder_mead_s=time.perf_counter() - t0, nelder_mead_loss=float(nm.fun), nelder_mead_nfev=int(nm.nfev))
    out["speedup_vs_least_squares"] = out["scipy_least_squares_s"] / t_gj
    out["speedup_vs_nelder_mead"] = out["nelder_mead_s"] / t_gj
    return out


if __name__ == "__main__":
    main()
