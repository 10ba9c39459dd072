"""Where a compiled driver program spends its time, kernel by kernel.

``python -m benchmarks.kernels [--lanes N] [--top K]`` compiles a batch of ``N`` drained
paths (``vmap`` over ``M``, the sweep's first-pass step budget), runs it under JAX's
profiler with XLA:CPU's per-kernel trace events on, and prints one JSON line: the batch's
seconds per lane, then the ``K`` kernels that took the most time (milliseconds per batch,
calls per batch, HLO name). ``--lanes 1`` profiles a single path. The kernels' names
are those of the optimised HLO, so ``compiled.as_text()`` tells what each one computes
(this is how the YNNPACK reductions, the sort and the small ``dot``s of the batched
programs were found).

It sets ``XLA_FLAGS`` itself (the command line's flags plus the trace events), so run it
as a fresh process.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import tempfile
import time


def profile(lanes=1000, top=25, repeats=3):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_enable_xprof_traceme=true").strip()
    import jax
    import jax.numpy as jnp

    import granjax as gj
    from granjax.sweep._sweep import FIRST_PASS_STEPS

    gj.configure_runtime(compilation_cache=False, exports=False)
    law = gj.EvesqueIsotropic()
    P = law.default_params()
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.2"))
    s0 = gj.initial_state(p=100.0, e=0.72)
    opts = gj.Options(rtol=1e-6, atol=1e-8, n_save=101, max_steps=FIRST_PASS_STEPS)
    Ms = jnp.linspace(1.5, 2.5, lanes)
    run = jax.jit(jax.vmap(lambda M: gj.simulate(law, dict(P, M=M), prog, s0, opts).q)).lower(Ms).compile()
    jax.block_until_ready(run(Ms))
    with tempfile.TemporaryDirectory() as folder:
        jax.profiler.start_trace(folder, create_perfetto_trace=True)
        t0 = time.perf_counter()
        for _ in range(repeats):
            jax.block_until_ready(run(Ms))
        seconds = (time.perf_counter() - t0) / repeats
        jax.profiler.stop_trace()
        trace = sorted(glob.glob(os.path.join(folder, "**", "*.json.gz"), recursive=True))[-1]
        doc = json.load(gzip.open(trace))
    events = doc["traceEvents"] if isinstance(doc, dict) else doc
    total, calls = collections.Counter(), collections.Counter()
    for e in events:
        # the kernels: XLA's thunks, not the executor's own spans nor Python's ("$...")
        if e.get("ph") == "X" and not e["name"].startswith(("$", "ThunkExecutor", "PjitFunction")):
            total[e["name"]] += e.get("dur", 0)
            calls[e["name"]] += 1
    kernels = [{"kernel": k, "ms": t / repeats / 1e3, "calls": calls[k] / repeats} for k, t in total.most_common(top)]
    return {"lanes": lanes, "batch_s": seconds, "per_lane_us": seconds / lanes * 1e6, "kernels": kernels}


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks.kernels")
    ap.add_argument("--lanes", type=int, default=1000)
    ap.add_argument("--top", type=int, default=25)
    args = ap.parse_args(argv)
    print(json.dumps(profile(args.lanes, args.top)))


if __name__ == "__main__":
    main()
