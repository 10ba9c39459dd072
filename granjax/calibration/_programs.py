"""Measured paths as programs: each lab test is simulated along its own path (drained at
its cell pressure, undrained, oedometric with its loading / unloading / reloading
segments) and compared at ``n_points`` measured values of its control (the kinds' table,
:mod:`._kinds`). Tests of one kind and one segment count form a **group** that is
simulated by one program (a loop over its tests: one compilation, whatever their number).

A residual is ``w_test w_qty w_kind (model - data) / (scale sqrt(n_points))``; ``scale``
is the test's largest |value| for stresses and the group's largest range for strains and
void ratios, so tests of very different length and stress level count alike."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._state import MaterialState
from .. import driver as st
from ..driver import Options
from ._kinds import COMPARED, OEDOMETER_SEATING_STRESS, STRESS_LIKE
from ._labdata import LabTest


def _segments(x):
    """Monotone segments of an oedometer's sig1: list of (start, end, direction)."""
    d = np.sign(np.diff(x))
    d[d == 0] = 1
    cuts = [0] + [i + 1 for i in range(1, len(d)) if d[i] != d[i - 1]] + [len(x) - 1]
    return [(cuts[j], cuts[j + 1], int(d[cuts[j]])) for j in range(len(cuts) - 1) if cuts[j + 1] > cuts[j]]


class Prepared(eqx.Module):
    """A group of tests simulated in one loop: arrays are leaves, the rest static. A
    group's tests share a kind, a segment count and a path (drained: the stress held;
    compression or extension: ``direction``)."""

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
    #: +1 compression (eps1 rises), -1 extension (eps1 falls); oedometers +1
    direction: int = eqx.field(static=True, default=1)


#: Measured control values per test at which a report's R² and RMSE (and an
#: uncertainty's bands and coverage) are computed.
SCORE_POINTS = 40

FIT_OPTIONS = Options(rtol=1e-6, atol=1e-8, n_save=201, adjoint="forward")



def initial_sigma(test: LabTest):
    """Initial principal stresses of a test's simulation: isotropic ``p0`` (oedometer:
    ``sig1 = p0``, the seating stress of ``_labdata.seat``, and ``sig3 = sig1 / 2``)."""
    if test.kind == "oedometric":
        s1 = float(test.p0)
        return jnp.array([s1, 0.5 * s1, 0.5 * s1])
    return jnp.full((3,), float(test.p0))


def drained_stage(held, rate, until):
    """The drained stage along a test's path: ``deps1 = rate`` (signed) with the cell
    pressure (``"sig3"``), the axial stress (``"sig1"``) or ``p`` (``"p"``) constant."""
    if held == "sig3":
        return st.drained_triaxial(rate, until)
    if held == "p":
        return st.constant_p(rate, until)
    S = [[1.0, 0.0, 0.0], [0.0, 1.0, -1.0], [0.0, 0.0, 0.0]]  # ds1 = 0, ds2 - ds3 = 0
    E = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]   # deps1 = rate
    return st.rows(S, E, [0.0, 0.0, rate], until)


def program_for(test: LabTest, rate=1e-3):
    """The program that simulates ``test`` along its measured path, and its segment count."""
    if test.kind in ("drained", "undrained"):
        d = test.direction
        until = f"eps1 {'>=' if d > 0 else '<='} {float(test.data['eps1'][-1])}"
        stage = drained_stage(test.path, d * rate, until) if test.kind == "drained" else st.undrained(d * rate, until)
        return st.program(stage), 1
    sig = np.maximum(test.data["sig1"], OEDOMETER_SEATING_STRESS * 1.001)
    stages = []
    for a, b, d in _segments(sig):
        stages.append(st.oedometric(d * 1.0, f"sig1 {'>=' if d > 0 else '<='} {float(sig[b])}"))
    return st.program(stages), len(stages)


def _stops_of(test):
    if test.kind != "oedometric":
        return [float(test.data["eps1"][-1])]
    sig = np.maximum(test.data["sig1"], OEDOMETER_SEATING_STRESS * 1.001)
    return [float(sig[b]) for a, b, d in _segments(sig)]


def _pick(test: LabTest, n_points):
    ctrl = test.data[test.control]
    if test.kind == "oedometric":
        # the seated record: from the seating (test.first) on, above the seating stress
        rows = np.flatnonzero((np.arange(len(ctrl)) >= test.first) & (ctrl >= OEDOMETER_SEATING_STRESS))
        idx = np.unique(rows[np.round(np.linspace(0, len(rows) - 1, n_points)).astype(int)])
        idx = np.resize(idx, n_points)
        return np.sort(idx)
    d = test.direction
    targets = np.linspace(ctrl[0], ctrl[-1], n_points)
    return np.clip(np.searchsorted(d * ctrl, d * targets), 0, len(ctrl) - 1)


def residual_scale(quantity, values):
    """Each test's scale of ``quantity`` in a group's residuals, from its sampled measured
    ``values`` (tests x points): a stress's largest magnitude in the test, a strain's (or
    void ratio's) largest range over the group's tests; 1 where that is 0."""
    values = np.asarray(values)
    if quantity in STRESS_LIKE:
        scale = np.max(np.abs(values), axis=1)
    else:
        scale = np.full(values.shape[0], np.max(np.ptp(values, axis=1)))
    return np.where(scale > 0, scale, 1.0)


def prepare_tests(tests, n_points=40, weights=None, quantity_weights=None, law=None, params=None, kind_weights=None):
    """Group tests (kind, segment count) and sample ``n_points`` per test. A residual's
    weight is ``weights[test id] * quantity_weights[quantity] * kind_weights[kind]``
    (each 1 where not given): ``kind_weights`` balance a joint fit of drained, undrained
    and oedometric tests."""
    weights = weights or {}
    quantity_weights = quantity_weights or {}
    kind_weights = kind_weights or {}
    groups = {}
    for t in tests:
        prog, n_seg = program_for(t)
        path = t.path if t.kind == "drained" else None
        groups.setdefault((t.kind, n_seg, path, t.direction), []).append((t, prog))
    out = []
    for (kind, n_seg, _, direction), items in groups.items():
        qtys = COMPARED[kind]
        xs, segs, stops, sigmas, vs = [], [], [], [], []
        data = {q: [] for q in qtys}
        for t, _ in items:
            idx = _pick(t, n_points)
            ctrl = t.data[t.control]
            if kind == "oedometric":
                sig = np.maximum(t.data["sig1"], OEDOMETER_SEATING_STRESS * 1.001)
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
            scale = residual_scale(q, np.asarray(data[q]))
            w[q] = jnp.asarray(
                np.array([weights.get(t.id, 1.0) for t, _ in items]) * quantity_weights.get(q, 1.0)
                * kind_weights.get(kind, 1.0)
                / (scale * np.sqrt(n_points))
            )
        state0 = MaterialState(sigma=jnp.asarray(np.stack(sigmas)), eps=jnp.zeros((len(items), 3)),
                               v=jnp.asarray(vs), x=None)
        out.append(Prepared(kind=kind, n_seg=n_seg, program=items[0][1].structural(), state0=state0,
                             stops=jnp.asarray(stops), x=jnp.asarray(np.stack(xs)), seg=jnp.asarray(np.stack(segs)),
                             data={q: jnp.asarray(np.stack(v)) for q, v in data.items()}, weight=w,
                             tests=tuple(t for t, _ in items), direction=direction))
    return out


def _with_stops(program, stops):
    return st.Program(stages=tuple(_replace_stop(s, stops[k]) for k, s in enumerate(program.stages)))


def _replace_stop(stage, value):
    return eqx.tree_at(lambda s: s.until.value, stage, jnp.asarray(value, dtype=float))
