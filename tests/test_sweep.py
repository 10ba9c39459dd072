"""Sensitivity studies: designs, Sobol estimators, vmapped/chunked/resumed/multi-device
sweeps, quantities of interest, local Jacobians, ``granjax sweep``."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import granjax as gj
from granjax import _cli
from granjax.sweep import _designs as ds
from granjax.sweep import _sweep as sw
from granjax._status import ConfigError
from granjax.sweep._quantities import Run, parse_quantity
from granjax.sweep._sobol import ishigami, ishigami_indices, sobol_indices
from granjax.sweep._job import parse_sweep, run_sweep

ROOT = Path(__file__).resolve().parents[1]
LAW = gj.EvesqueIsotropic()
PARAMS = LAW.default_params()
DRAINED = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.15"))
VARS = (ds.Variable("M", "uniform", 1.6, 2.4), ds.Variable("initial.e", "uniform", 0.65, 0.85),
        ds.Variable("stages.0.until", "uniform", 0.1, 0.15))
QUANTS = ["peak_eta", "eps1_at_peak_eta", "epsv_at(eps1=0.05)", "dilatancy_origin", "critical_state_p"]
OPTS = gj.Options(rtol=1e-6, atol=1e-8, max_steps=1024)


def _sweep():
    return gj.make_sweep(LAW, PARAMS, DRAINED, {"p": 100.0, "e": 0.7}, [v.name for v in VARS], QUANTS, OPTS)


@pytest.fixture(scope="module")
def design():
    return ds.latin_hypercube(VARS, 6, seed=3)


@pytest.fixture(scope="module")
def full(design):
    """The reference: the whole design in one chunk."""
    return sw.evaluate_sweep(_sweep(), design.x, chunk=6)


# --- designs and estimators ---------------------------------------------------------------


def test_designs_cover_their_distributions():
    v = (ds.Variable("a", "uniform", 1.0, 3.0), ds.Variable("b", "loguniform", 1e-2, 1.0),
         ds.Variable("c", "normal", 5.0, 2.0))
    lhs = ds.latin_hypercube(v, 50, seed=1)
    # one sample per equal-probability stratum of every variable
    u = np.stack([(lhs.x[:, 0] - 1) / 2, np.log(lhs.x[:, 1] / 1e-2) / np.log(100)], axis=1)
    for j in range(2):
        assert sorted(np.floor(u[:, j] * 50).astype(int)) == list(range(50))
    g = ds.grid(v, [3, 2, 4])
    assert g.x.shape == (24, 3) and set(g.x[:, 0]) == {1.0, 2.0, 3.0} and set(g.x[:, 1]) == {1e-2, 1.0}
    s = ds.saltelli(v, 8, seed=0)
    A, B = s.x[:8], s.x[8:16]
    for i in range(3):  # AB_i is A with column i from B
        AB = s.x[16 + 8 * i:24 + 8 * i]
        assert np.array_equal(AB[:, i], B[:, i]) and np.array_equal(np.delete(AB, i, 1), np.delete(A, i, 1))
    sob = ds.sobol(v, 1024, seed=0)
    assert abs(np.mean(sob.x[:, 2]) - 5.0) < 0.05 and abs(np.std(sob.x[:, 2]) - 2.0) < 0.05
    with pytest.raises(ValueError, match="power of two"):
        ds.sobol(v, 100)
    with pytest.raises(ValueError, match="sweep.variables.a: high"):
        ds.Variable("a", "uniform", 2.0, 1.0)
    with pytest.raises(ValueError, match="dist = 'beta'"):
        ds.Variable("a", "beta", 0.0, 1.0)


def test_sobol_indices_of_ishigami_match_closed_forms():
    v = [ds.Variable(f"x{i}", "uniform", -np.pi, np.pi) for i in range(3)]
    d = ds.saltelli(v, 2**13, seed=1)
    idx = sobol_indices(ishigami(d.x), d.n_base, 3, bootstrap=300, confidence=0.99, seed=0)
    S1, ST = ishigami_indices()
    for key, exact in (("S1", S1), ("ST", ST)):
        assert np.all(idx[f"{key}_lo"] <= exact) and np.all(exact <= idx[f"{key}_hi"]), (key, idx[key], exact)
        assert np.max(np.abs(idx[key] - exact)) < 0.03
        assert np.all(idx[f"{key}_hi"] - idx[f"{key}_lo"] < 0.1)  # the intervals are informative
    # a wrong estimator (swapping A and B in S1) would leave the interval
    with pytest.raises(ValueError, match="expected n \\(d \\+ 2\\)"):
        sobol_indices(ishigami(d.x)[:-1], d.n_base, 3)


# --- evaluation ------------------------------------------------------------------------------


def test_vmapped_equals_loop_of_single_simulations(design, full):
    q, status = full
    assert np.all(status == 0)
    for i, x in enumerate(design.x):
        M, e0, until = x
        params = dict(PARAMS, M=M)
        prog = gj.program(gj.drained_triaxial(1e-3, gj.Condition("eps1", ">=", jnp.asarray(until))))
        s0 = gj.initial_state(p=100.0, e=e0)
        tr = gj.simulate(LAW, params, prog, s0, OPTS)
        c = tr.columns()
        run = Run(LAW, params, prog, s0)
        k = np.argmax(c["eta"])
        expect = [c["eta"][k], c["eps1"][k], np.interp(0.05, c["eps1"], c["epsv"]),
                  float(parse_quantity("dilatancy_origin")(tr, run)), c["p"][-1]]
        np.testing.assert_allclose(q[i], expect, rtol=1e-9, atol=1e-12)
        assert abs(c["eps1"][-1] - until) < 1e-9  # the program value was swept
    # dilatancy at the origin from the exact tangent: Rowe at sigma1 = sigma3
    np.testing.assert_allclose(q[:, 3], [float(parse_quantity("dilatancy_origin")(
        gj.simulate(LAW, dict(PARAMS, M=x[0]), DRAINED, gj.initial_state(p=100.0, e=0.7), OPTS),
        Run(LAW, dict(PARAMS, M=x[0]), DRAINED, None))) for x in design.x], rtol=1e-12)


def test_chunked_equals_unchunked(design, full):
    q, s = sw.evaluate_sweep(_sweep(), design.x, chunk=4)  # 4 + 2 (padded)
    np.testing.assert_allclose(q, full[0], rtol=1e-12, atol=1e-15)
    assert np.array_equal(s, full[1])


def test_the_tornado_and_local_sensitivities_reuse_the_sweeps_programs():
    """After the sweep, the tornado's rows (fewer than a chunk) run in the sweep's own
    chunk shape, padded, so no program is compiled for them; the quantities at the centre
    ride along with the local Jacobian's program; both are the sweep's own values."""
    import jax

    compiled = []

    def listen(event, duration, fun_name=None, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            compiled.append(fun_name)

    sweep, d = _sweep(), ds.latin_hypercube(VARS, 10, seed=5)
    q, _ = sw.evaluate_sweep(sweep, d.x, chunk=8)  # a chunk of 8 and one padded
    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        t = sw.tornado(sweep, d, chunk=8)  # 7 rows
        in_tornado = list(compiled)
        loc = sw.local_sensitivities(sweep, t["x0"])
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert "jit(<lambda>)" not in in_tornado, in_tornado  # the sweep's chunk program ran them
    assert "jit(evaluate)" not in compiled, compiled  # no program of the quantities alone
    x_low = t["x0"].copy()
    x_low[0] = VARS[0].range[0]
    q_low, _ = sw.evaluate_sweep(sweep, np.stack([x_low] * 8), chunk=8)
    np.testing.assert_allclose(t["low"][0], q_low[0], rtol=1e-12)
    np.testing.assert_allclose(loc["q0"], t["nominal"], rtol=1e-9)
    assert np.all(np.isfinite(loc["jacobian"])) and np.all(np.isfinite(q))


def test_resumed_equals_uninterrupted(design, tmp_path, monkeypatch):
    sweep = _sweep()
    ref = sw.evaluate_sweep(sweep, design.x, chunk=2)
    store = gj.ChunkStore(tmp_path, "k1")
    calls = []
    real_save = gj.ChunkStore.save

    class Interrupted(Exception):
        pass

    def save_then_stop(self, c, lo, hi, q, s):
        real_save(self, c, lo, hi, q, s)
        calls.append(c)
        if len(calls) == 2:
            raise Interrupted  # as a Ctrl-C would, after two finished chunks

    monkeypatch.setattr(gj.ChunkStore, "save", save_then_stop)
    with pytest.raises(Interrupted):
        sw.evaluate_sweep(sweep, design.x, chunk=2, store=store)
    monkeypatch.setattr(gj.ChunkStore, "save", real_save)
    assert sorted(p.name for p in (tmp_path / "chunks").glob("*.npz")) == ["00000.npz", "00001.npz"]
    computed = []
    orig = sw._BATCH
    monkeypatch.setattr(sw, "_BATCH", lambda s, x: computed.append(1) or orig(s, x))
    q, s = sw.evaluate_sweep(sweep, design.x, chunk=2, store=store)
    assert len(computed) == 1  # only the unfinished chunk ran
    assert np.array_equal(q, ref[0]) and np.array_equal(s, ref[1])
    # another sweep's chunks are never reused
    other = gj.ChunkStore(tmp_path, "k2")
    assert other.load(0, 0, 2) is None


@pytest.mark.slow
def test_sharded_over_four_devices_equals_one_device():
    script = textwrap.dedent("""
        import numpy as np, jax
        from granjax.sweep import _sweep as sw
        from _sweep_case import case
        assert jax.local_device_count() == 4, jax.local_device_count()
        s, x = case()
        q1, s1 = sw.evaluate_sweep(s, x, chunk=3, devices=1)
        q4, s4 = sw.evaluate_sweep(s, x, chunk=3, devices=4)
        assert np.array_equal(q1, q4) and np.array_equal(s1, s4), np.max(np.abs(q1 - q4))
        assert np.all(s1 == 0) and np.all(np.isfinite(q1))
        print("identical", q1.shape)
    """)
    # the suite's XLA flags too (tests/conftest.py), so that the one-device runs share
    # the cache's programs
    flags = f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=4".strip()
    env = dict(os.environ, XLA_FLAGS=flags,
               PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]))
    r = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "identical (14, 2)" in r.stdout


def test_user_quantity_and_bad_names():
    def q_over_p_end(traj, run):
        return traj.final("q") / traj.final("p")

    s = gj.make_sweep(LAW, PARAMS, DRAINED, {"p": 100.0, "e": 0.7}, ["M"], [q_over_p_end, "final(column='eta')"], OPTS)
    q, st = sw.evaluate_sweep(s, np.array([[2.0]]), chunk=1)
    assert st[0] == 0 and abs(q[0, 0] - q[0, 1]) < 1e-12
    with pytest.raises(ValueError, match="not a parameter of law 'evesque'"):
        gj.make_sweep(LAW, PARAMS, DRAINED, {"p": 100.0, "e": 0.7}, ["Mx"], ["peak_eta"])
    with pytest.raises(ValueError, match="the program has 1 stage"):
        gj.make_sweep(LAW, PARAMS, DRAINED, {"p": 100.0, "e": 0.7}, ["stages.3.until"], ["peak_eta"])
    with pytest.raises(ValueError, match="unknown quantity 'peak'"):
        parse_quantity("peak")
    with pytest.raises(ValueError, match="duplicate label"):
        gj.make_sweep(LAW, PARAMS, DRAINED, {"p": 100.0, "e": 0.7}, ["M"], ["peak_eta", "peak_eta"])


def test_config_errors_name_the_field(tmp_path):
    base = {"law": {"name": "evesque"}, "initial": {"p": 100.0, "e": 0.7},
            "stages": [{"preset": "oedometric", "rate": 1e-3, "until": "sig1 >= 400"}]}
    cases = [
        ({"variables": {"M": {"dist": "uniform", "low": 1.0}}, "quantities": ["K0"]}, "sweep.variables.M: missing high"),
        ({"variables": {"M": {"dist": "uniform", "low": 1.0, "high": 2.0}}, "quantities": ["K0"], "n": 100},
         "power of two"),
        ({"variables": {"M": {"dist": "uniform", "low": 1.0, "high": 2.0}}, "quantities": []}, "sweep.quantities"),
        ({"variables": {"Q": {"dist": "uniform", "low": 1.0, "high": 2.0}}, "quantities": ["K0"]},
         "sweep.variables.Q"),
        ({"variables": {"M": {"dist": "uniform", "low": 1.0, "high": 2.0}}, "quantities": ["K0"], "chunks": 4},
         "sweep: unknown key"),
        ({"variables": {"M": {"dist": "uniform", "low": 1.0, "high": 2.0}}, "quantities": ["K0"], "design": "x"},
         "sweep.design = 'x'"),
    ]
    for spec, msg in cases:
        with pytest.raises(ConfigError, match=msg):
            parse_sweep(dict(base, sweep=spec))


# --- the command: K0 depends on M alone -------------------------------------------------------


@pytest.mark.slow
def test_sweep_command_oedometric_K0_is_controlled_by_M(tmp_path, monkeypatch):
    (tmp_path / "myq.py").write_text("def s3_end(traj, run):\n    return traj.final('sig3')\n")
    cfg = tmp_path / "k0.toml"
    cfg.write_text(textwrap.dedent("""
        [law]
        name = "evesque"
        [initial]
        p = 20.0
        e = 0.7
        [[stages]]
        preset = "oedometric"
        rate = 1.0e-3
        until = "sig1 >= 2000"
        [solver]
        rtol = 1.0e-7
        atol = 1.0e-9
        max_steps = 1024
        [sweep]
        design = "saltelli"
        n = 64
        chunk = 128
        bootstrap = 100
        quantities = ["K0", "myq:s3_end"]
        [sweep.variables]
        M = { dist = "uniform", low = 1.5, high = 2.5 }
        E_ref = { dist = "loguniform", low = 3.0e4, high = 1.2e5 }
        "initial.e" = { dist = "uniform", low = 0.62, high = 0.85 }
    """))
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "out"
    assert _cli.main(["sweep", str(cfg), "-o", str(out)]) == 0
    for f in ("samples.csv", "quantities.csv", "quantities.npz", "indices.json", "scatter.png", "tornado.png",
              "indices.png"):
        assert (out / f).exists(), f
    doc = json.loads((out / "indices.json").read_text())
    k0 = doc["sobol"]["by_quantity"]["K0"]
    assert doc["design"]["runs"] == 64 * 5 and doc["sobol"]["n_base_used"] == 64
    assert k0["ST"]["M"] > 0.95 and k0["S1"]["M"] > 0.9
    assert k0["ST"]["E_ref"] < 0.02 and k0["ST"]["initial.e"] < 0.02
    # the K0 values themselves: near Rowe's asymptote (1 + sqrt(9 + 8M)) / (4 (1 + M))
    z = np.load(out / "quantities.npz")
    M = z["x"][:, 0]
    np.testing.assert_allclose(z["quantities"][:, 0], gj.oedometric_K0_rowe(M), rtol=2e-3)
    # local Jacobian against central differences of the same evaluation
    sweep, design, settings = sw_from(cfg)
    x0 = np.array(list(doc["local"]["x0"].values()))
    J = np.array([[doc["local"]["jacobian"][lab][n] for n in design.names] for lab in ("K0", "s3_end")])
    h = 1e-6 * np.abs(x0)
    rows = np.concatenate([x0 + np.diag(h), x0 - np.diag(h)])
    q, _ = sw.evaluate_sweep(sweep, rows, chunk=128)
    fd = ((q[:3] - q[3:]) / (2 * h[:, None])).T
    q0 = np.array([doc["local"]["q0"][lab] for lab in ("K0", "s3_end")])
    scale = 1e-8 * np.abs(q0)[:, None] / np.abs(x0)[None, :]  # below the solver's own noise
    assert np.all(np.abs(J - fd) <= 1e-5 * np.abs(fd) + scale), (J, fd)
    assert abs(J[0, 0]) > 1e3 * scale[0, 0]  # dK0/dM is resolved, not noise
    # rerunning resumes: nothing to compute, same numbers
    res = run_sweep(sweep, design, dict(settings, local=False, tornado=False), out, progress=False)
    assert np.array_equal(res.quantities, z["quantities"])


def sw_from(cfg):
    from granjax.sweep._job import load_sweep

    return load_sweep(cfg)


@pytest.mark.slow
def test_two_host_sweep_equals_one_process(tmp_path):
    """Two processes joined by jax.distributed.initialize share the chunks through one
    folder; each returns the whole result, equal to a one-process run."""
    import socket

    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = str(s.getsockname()[1])
    # the hosts inherit this process's environment: its XLA flags (tests/conftest.py's
    # configure_runtime) and the suite's XLA setting, so they compile the same programs
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "tests")]))
    script = str(ROOT / "tests" / "_multihost_sweep.py")
    procs = [subprocess.Popen([sys.executable, script, str(r), port, str(tmp_path)], env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for r in (0, 1)]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (out, errs) in zip(procs, outs):
        assert p.returncode == 0, errs[-3000:]
    q0, q1 = np.load(tmp_path / "q0.npy"), np.load(tmp_path / "q1.npy")
    assert np.array_equal(q0, q1)
    from _sweep_case import case

    s, x = case()
    q, _ = sw.evaluate_sweep(s, x, chunk=3)
    assert np.array_equal(q, q0)  # the same programs as this process's


def test_the_first_pass_with_a_small_step_budget_changes_no_result(monkeypatch):
    """A chunk runs first with FIRST_PASS_STEPS steps per phase (a smaller dense-output
    buffer per run); the runs that ran out of them run again with the sweep's own
    max_steps. Same results, bit for bit, as one pass; once most runs of a chunk needed
    the second pass, the next chunks go straight to it."""
    opts = gj.Options(rtol=1e-6, atol=1e-8, max_steps=64)
    s = gj.make_sweep(LAW, PARAMS, DRAINED, {"p": 100.0, "e": 0.7}, ["stages.0.until"], ["peak_eta"], opts)
    x = np.array([[0.15], [0.12], [0.002], [0.004], [0.13], [0.003]])  # long, long, short, ...
    monkeypatch.setattr(sw, "FIRST_PASS_STEPS", 10**9)
    ref = sw.evaluate_sweep(s, x, chunk=2)
    assert np.all(ref[1] == 0)
    budgets = []
    batch = sw._BATCH
    monkeypatch.setattr(sw, "_BATCH", lambda sweep, xs: budgets.append(sweep.options.max_steps) or batch(sweep, xs))
    monkeypatch.setattr(sw, "FIRST_PASS_STEPS", 8)  # the short paths take fewer, the long ones more
    q, st = sw.evaluate_sweep(s, x, chunk=2)
    assert np.array_equal(q, ref[0]) and np.array_equal(st, ref[1])
    # chunk 1: both runs ran out (8, then 64); from there on, one pass at 64
    assert budgets == [8, 64, 64, 64]
