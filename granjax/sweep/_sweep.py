"""Vmapped sensitivity studies: ``granjax sweep CONFIG.toml`` (docs/sweep.md).

A :class:`~granjax.Sweep` (:mod:`._model`) maps one row ``x`` of a design (law parameters, initial state, program
values) to the quantities of interest of one simulation, as a pure JAX function
(:meth:`Sweep.evaluate`). :func:`run_sweep` evaluates a whole design

* in chunks of fixed size (one compilation; the last chunk is padded), so memory is
  bounded by the chunk, not by the design;
* sharded over all local devices (``jax.shard_map`` over a 1-D mesh ``"batch"``; each
  device integrates its own slice, no communication inside the loop);
* streaming every finished chunk to ``DIR/chunks/`` (atomic writes), so an interrupted
  sweep keeps what it finished and a second call with the same config resumes.

Variable names: a law parameter (``"M"``, or ``"params.M"``), ``"initial.p"``,
``"initial.e"``, ``"initial.v"``, ``"initial.OCR"``, ``"initial.p_c"``, or a program
value ``"stages.K.until"`` (the stop value of stage ``K``) and ``"stages.K.rate"`` (its
driving rate; a rows stage's rates are scaled together).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass, field

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._jit import filter_jit
from .._rows import chunk_rows, padded
from .._status import Status
from ..driver import FIRST_PASS_STEPS, with_max_steps
from ._designs import Design
from ._model import Sweep


_BATCH = filter_jit(lambda sweep, xs: jax.vmap(sweep.evaluate)(xs))

def _with_max_steps(sweep: Sweep, max_steps: int) -> Sweep:
    return eqx.tree_at(lambda s: s.options, sweep, with_max_steps(sweep.options, max_steps))


def evaluate_sweep(sweep: Sweep, x, chunk=1024, devices=None, progress=False, store=None, timeout=86400.0):
    """Quantities ``(N, k)`` and status codes ``(N,)`` of every row of ``x`` (N, d).

    ``chunk``: rows per vmapped call (the last chunk is padded, so there is one compiled
    shape); ``devices``: how many local devices to use (default: all). With several,
    consecutive chunks are committed one per device and dispatched asynchronously, so
    the devices integrate concurrently with no communication inside the solver loop;
    every device runs the same chunk shape, so the results do not depend on the device
    count (bit for bit). (diffrax's event root finder does not trace under
    ``shard_map``/GSPMD-sharded arguments in this JAX/equinox version; per-device
    dispatch needs neither.) ``store``: a :class:`ChunkStore` that finished chunks are
    written to and resumed from. Each chunk runs first with a budget of
    :data:`FIRST_PASS_STEPS` steps per phase, and its runs that ran out of it again with
    the sweep's ``max_steps`` (same results; a smaller dense-output buffer per run).

    **Several hosts** (after ``jax.distributed.initialize``): process ``r`` of ``P``
    integrates chunks ``r, r + P, ...`` on its local devices and writes them to the
    store, which must be a folder every host sees; then each process waits (at most
    ``timeout`` s) for the others' chunks and returns the whole result.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[1] != len(sweep.names):
        raise ValueError(f"sweep: design rows have shape {x.shape}; expected (N, {len(sweep.names)})")
    n_dev = jax.local_device_count() if devices is None else int(devices)
    if not 1 <= n_dev <= jax.local_device_count():
        raise ValueError(f"sweep: devices = {devices}; this process sees {jax.local_device_count()}")
    chunk = chunk_rows(chunk, len(x))
    device_list = jax.local_devices()[:n_dev] if n_dev > 1 else [None]
    n_chunks = -(-len(x) // chunk)
    qs = np.full((len(x), len(sweep.quantities)), np.nan)
    status = np.full((len(x),), Status.SKIPPED.code, dtype=np.int32)
    n_proc, rank = jax.process_count(), jax.process_index()
    if n_proc > 1 and store is None:
        raise ValueError("sweep: a multi-host run (jax.distributed) needs an output folder shared by all hosts")
    todo = []
    for c in range(n_chunks):
        lo, hi = c * chunk, min((c + 1) * chunk, len(x))
        cached = store.load(c, lo, hi) if store is not None else None
        if cached is None:
            if c % n_proc == rank:  # multi-host: every process takes every n_proc-th chunk
                todo.append((c, lo, hi))
        else:
            qs[lo:hi], status[lo:hi] = cached
    place = lambda sw, d: sw if d is None else jax.device_put(sw, d)  # noqa: E731
    full = {d: place(sweep, d) for d in device_list}
    two_pass = FIRST_PASS_STEPS < sweep.options.max_steps
    first = {d: place(_with_max_steps(sweep, FIRST_PASS_STEPS), d) for d in device_list} if two_pass else full

    def run(sw, xc, d):
        return _BATCH(sw, jnp.asarray(xc) if d is None else jax.device_put(xc, d))

    t0, done = time.perf_counter(), 0
    for g in range(0, len(todo), n_dev):
        group = todo[g:g + n_dev]
        outs = [run(first[d], padded(x[lo:hi], chunk), d)  # asynchronous dispatch
                for (c, lo, hi), d in zip(group, device_list)]
        n_again = 0
        for (c, lo, hi), (q, s), d in zip(group, outs, device_list):
            q, s = np.array(q)[: hi - lo], np.array(s)[: hi - lo]
            again = np.flatnonzero(s == Status.MAX_STEPS.code) if first is not full else np.zeros(0, int)
            if again.size:  # the runs that ran out of the first pass's steps
                q2, s2 = run(full[d], padded(x[lo:hi][again], chunk), d)
                q[again], s[again] = np.asarray(q2)[: again.size], np.asarray(s2)[: again.size]
                n_again += again.size
            qs[lo:hi], status[lo:hi] = q, s
            if store is not None:
                store.save(c, lo, hi, qs[lo:hi], status[lo:hi])
            done += hi - lo
        if progress:
            rate = done / (time.perf_counter() - t0)
            left = sum(hi - lo for _, lo, hi in todo[g + n_dev:]) / rate if rate > 0 else float("nan")
            n_bad = int(sum((status[lo:hi] != Status.OK.code).sum() for _, lo, hi in group))
            print(f"[sweep] chunks {g + len(group)}/{len(todo)}: {done} runs, {rate:.0f} runs/s (incl. compile), "
                  f"{n_bad} failed, ETA {left:.0f} s", file=sys.stderr, flush=True)
        if first is not full and n_again > sum(hi - lo for _, lo, hi in group) // 2:
            first = full  # most runs need the full budget: skip the first pass from here
    if n_proc > 1:
        _gather(store, qs, status, chunk, timeout)
    return qs, status


def _gather(store, qs, status, chunk, timeout):
    """Multi-host: wait for the other processes' chunks in the shared folder, read them."""
    t0 = time.perf_counter()
    missing = list(range(-(-len(qs) // chunk)))
    while missing:
        left = []
        for c in missing:
            lo, hi = c * chunk, min((c + 1) * chunk, len(qs))
            got = store.load(c, lo, hi)
            if got is None:
                left.append(c)
            else:
                qs[lo:hi], status[lo:hi] = got
        missing = left
        if missing:
            if time.perf_counter() - t0 > timeout:
                raise TimeoutError(f"sweep: chunks {missing[:5]}... of other hosts did not appear in "
                                   f"{store.folder}/chunks within {timeout} s")
            time.sleep(0.5)


# --- local sensitivities ----------------------------------------------------------------------
def local_sensitivities(sweep: Sweep, x0):
    """Jacobian ``d q_i / d x_j`` at ``x0`` (forward mode through the whole simulation)
    and the normalised elasticities ``(x_j / q_i) d q_i / d x_j``."""
    fwd = eqx.tree_at(lambda s: s.options, sweep, dataclasses.replace(sweep.options, adjoint="forward"))
    x0 = jnp.asarray(x0, dtype=float)
    def quantities(x):  # the quantities and their status ride along with the Jacobian: one program
        out = fwd.evaluate(x)
        return out[0], out

    J, (q0, status) = filter_jit(jax.jacfwd(quantities, has_aux=True))(x0)
    q0, J = np.asarray(q0), np.asarray(J)
    with np.errstate(divide="ignore", invalid="ignore"):
        elasticity = J * np.asarray(x0)[None, :] / q0[:, None]
    return {"x0": np.asarray(x0), "q0": q0, "status": int(status), "jacobian": J, "elasticity": elasticity}


def tornado(sweep: Sweep, design: Design, chunk=1024, devices=None):
    """Quantities at the nominal point and with each variable alone at its low and high
    value (:attr:`~granjax.sweep._designs.Variable.range`): rows ``nominal, low_1, high_1, ...``.

    The rows run in chunks of the design's own shape (``chunk`` rows, or the design's
    size where it is smaller; the rows padded), so the sweep's compiled programs serve
    them: a chunk's run costs less than compiling a program of a new shape."""
    x0 = np.array([v.center for v in design.variables])
    rows = [x0]
    for j, v in enumerate(design.variables):
        for val in v.range:
            r = x0.copy()
            r[j] = val
            rows.append(r)
    rows = np.stack(rows)
    shape = chunk_rows(chunk, len(design.x))  # the design's own chunk in evaluate_sweep
    rows_in = padded(rows, shape) if len(rows) < shape else rows
    q, s = evaluate_sweep(sweep, rows_in, chunk=shape, devices=devices)
    q, s = q[: len(rows)], s[: len(rows)]
    return {"x0": x0, "nominal": q[0], "low": q[1::2], "high": q[2::2], "status": s}


@dataclass


class SweepResult:
    """A finished (or partial) sweep: the design, ``quantities`` (N, k) with their
    ``labels``, ``status`` (N,), and the indices/local sensitivities when computed."""

    design: Design
    labels: tuple
    quantities: np.ndarray
    status: np.ndarray
    sobol: dict | None = None
    local: dict | None = None
    tornado: dict | None = None
    info: dict = field(default_factory=dict)

    @property
    def ok(self):
        return self.status == Status.OK.code
