"""What compiles once: the jit key is the program's structure only."""

import jax.numpy as jnp
import numpy as np
import pytest

import granjax as gj
from granjax.driver._simulate import num_traces
from granjax.sweep._quantities import Quantity

LAW = gj.EvesqueIsotropic()
P = LAW.default_params()
S0 = gj.initial_state(p=100.0, e=0.7)


def _run(stage, options=None):
    return gj.check(gj.simulate(LAW, P, gj.program(stage), S0, options or gj.Options(rtol=1e-6, atol=1e-8)))


def test_presets_of_one_row_shape_stop_quantities_and_tolerances_share_one_compilation():
    _run(gj.drained_triaxial(1e-3, "eps1 >= 0.02"))
    n0 = num_traces()
    runs = [
        _run(gj.drained_extension(1e-3, "eps1 <= -0.01")),             # another preset, same rows shape
        _run(gj.drained_triaxial(2e-3, "q >= 80")),                   # another stop quantity and operator
        _run(gj.oedometric(1.0, "sig1 >= 300")),                       # pure stress / strain rows
        _run(gj.drained_triaxial(1e-3, "eps1 >= 0.02"), gj.Options(rtol=1e-7, atol=1e-9, event_tol=1e-11)),
    ]
    assert num_traces() == n0, "a name, a stop quantity or a tolerance recompiled the driver"
    c = [r.columns() for r in runs]
    assert abs(c[0]["eps1"][-1] + 0.01) < 1e-9
    assert abs(c[1]["q"][-1] - 80.0) < 1e-6
    assert abs(c[2]["sig1"][-1] - 300.0) < 1e-6
    # a new structure (here: a saving layout no other test uses) does compile, once
    n1 = num_traces()
    _run(gj.drained_triaxial(1e-3, "eps1 >= 0.02"), gj.Options(rtol=1e-6, atol=1e-8, n_save=37))
    _run(gj.drained_extension(1e-3, "eps1 <= -0.01"), gj.Options(rtol=1e-6, atol=1e-8, n_save=37))
    assert num_traces() == n1 + 1


def test_quantities_of_one_label_with_other_functions_do_not_share_a_compiled_sweep():
    """Quantity.fn was left out of the static comparison: two sweeps whose quantities
    shared a label shared a compiled function, and one returned the other's numbers."""
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.02"))
    qa = Quantity("x", lambda tr, run: tr.final("q"))
    qb = Quantity("x", lambda tr, run: tr.final("p"))
    assert qa != qb
    xs = np.array([[1.8], [2.2]])
    out = []
    for q in (qa, qb):
        sw = gj.make_sweep(LAW, P, prog, {"p": 100.0, "e": 0.7}, ["M"], [q])
        vals, status = gj.evaluate_sweep(sw, xs, chunk=2)
        assert np.all(np.asarray(status) == 0)
        out.append(np.asarray(vals)[:, 0])
    q_final = [float(_run_M(M).final("q")) for M in (1.8, 2.2)]
    p_final = [float(_run_M(M).final("p")) for M in (1.8, 2.2)]
    np.testing.assert_allclose(out[0], q_final, rtol=1e-6)
    np.testing.assert_allclose(out[1], p_final, rtol=1e-6)


def _run_M(M):
    return gj.simulate(LAW, dict(P, M=jnp.asarray(M)), gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.02")), S0,
                       gj.Options(rtol=1e-6, atol=1e-8))


def _diffeqsolves(law, params, prog, state0):
    """How many diffeqsolves the driver traces for ``prog`` (each is compiled)."""
    import jax

    from granjax.driver._simulate import integrate
    from granjax._state import as_leaves

    p, s, o = as_leaves((params, state0, gj.Options()))
    return str(jax.make_jaxpr(lambda p_, s_: integrate(law, p_, prog.structural(), s_, o))(p, s)).count(
        "name=diffeqsolve")


CYCLE = [gj.drained_triaxial(1e-3, "q >= 150"), gj.drained_triaxial(-1e-3, "q <= 20"),
         gj.drained_triaxial(1e-3, "q >= 200"), gj.drained_extension(1e-3, "q <= 0")]


def test_a_run_of_stages_switches_and_branches_trace_one_diffeqsolve():
    """A run of stages of one structure, a law's switches and the paper's two row sets are
    each one lax.scan: one diffeqsolve per run (the driver traced one per phase before)."""
    assert _diffeqsolves(LAW, P, gj.program(CYCLE), S0) == 1
    assert _diffeqsolves(LAW, P, gj.program(gj.undrained(1e-3, "eps1 >= 0.05")), S0) == 1
    mcc = gj.modified_cam_clay()
    Pc = mcc.default_params()
    und = gj.program(gj.undrained(1e-3, "eps1 >= 0.05"))  # two row sets x (1 + max_switches) phases
    assert _diffeqsolves(mcc, Pc, und, mcc.initial_state(Pc, p=100.0)) == 1
    # rows are leaves: isotropic consolidation and the drained cycle are one run; an
    # undrained stage (another drainage and bifurcation rule) starts a second
    assert _diffeqsolves(LAW, P, gj.program(gj.isotropic(1.0, "p >= 150"), *CYCLE), S0) == 1
    two = gj.program(gj.isotropic(1.0, "p >= 150"), *CYCLE, gj.undrained(1e-3, "eps1 >= 0.1"))
    assert _diffeqsolves(LAW, P, two, S0) == 2


def test_a_run_of_stages_equals_the_stages_run_one_by_one():
    opts = gj.Options(rtol=1e-8, atol=1e-10)
    whole = gj.check(gj.simulate(LAW, P, gj.program(CYCLE), S0, opts))
    state = S0
    for k, stage in enumerate(CYCLE):
        tr = gj.check(gj.simulate(LAW, P, gj.program(stage), state, opts))
        ends = whole.t_end
        mine = np.asarray(whole.stage) == k
        for col in ("sigma", "eps", "v"):
            np.testing.assert_allclose(np.asarray(getattr(whole, col))[mine], np.asarray(getattr(tr, col)),
                                       rtol=1e-12, atol=1e-12, err_msg=f"stage {k} {col}")
        assert int(whole.status[k]) == 0 and float(ends[k]) > 0
        state = gj.MaterialState(sigma=tr.sigma[-1], eps=tr.eps[-1], v=tr.v[-1], x=tr.x[-1])


_VMAPPED_OVER_E = """
import jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_enable_compilation_cache", False)  # compile here, whatever the cache holds
import granjax as gj
law = gj.EvesqueIsotropic(); P = law.default_params()
prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.2"))
opts = gj.Options(rtol=1e-6, atol=1e-8, n_save=11, max_steps=64)
f = jax.jit(jax.vmap(lambda e: gj.simulate(law, P, prog, gj.initial_state(p=100.0, e=e), opts).q[-1]))
print(f(jnp.linspace(0.6, 0.8, 4)))
"""


def test_a_sweep_over_the_initial_state_compiles_without_xla_error_lines():
    """A batch over the initial void ratio (what ``granjax sweep`` runs on ``initial.e``)
    made XLA's algebraic simplifier report a circular simplification loop, a dozen lines
    per compile: the stop condition read its quantity with a gather from the batched
    vector of quantities. Compiled with XLA's passes (a subprocess: the suite's own
    process compiles without them)."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    r = subprocess.run([sys.executable, "-c", _VMAPPED_OVER_E], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    q = np.array(r.stdout.strip().strip("[]").split(), dtype=float)
    assert q.shape == (4,) and np.all(np.isfinite(q)) and np.all(q > 0)
    assert "algebraic_simplifier" not in r.stderr and "circular" not in r.stderr, r.stderr[-2000:]


def test_the_measured_cpu_flags_are_preferred_only_where_safe():
    from granjax._xla import FLAGS, prefer_measured_cpu_flags as prefer

    settings = " ".join(setting for _, setting in FLAGS)
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    assert prefer(env, "0.10.2", started=False)
    assert env["XLA_FLAGS"] == f"--xla_force_host_platform_device_count=2 {settings}"  # appended, the rest kept
    assert not prefer(env, "0.10.2", started=False) and env["XLA_FLAGS"].count(FLAGS[0][1]) == 1  # once
    for version in ("0.9.2", "0.11.0", "1.0.0"):  # untested jaxlibs: XLA aborts on an unknown flag
        assert not prefer({}, version, started=False)
    assert not prefer({}, "0.10.2", started=True)  # the backend read XLA_FLAGS already
    # a flag the user named is theirs; the other one is still appended
    mine = {"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}
    assert prefer(mine, "0.10.2", started=False)
    assert mine["XLA_FLAGS"] == f"--xla_cpu_use_fusion_emitters=true {FLAGS[1][1]} {FLAGS[2][1]}"
    assert not prefer({"XLA_FLAGS": " ".join(f"--{name}=x" for name, _ in FLAGS)}, "0.10.2", started=False)
    assert not prefer({"GRANJAX_XLA_DEFAULTS": "0"}, "0.10.2", started=False)
    empty = {}
    assert prefer(empty, "0.10.0rc1", started=False) and empty["XLA_FLAGS"] == settings


def test_configure_runtime_sets_the_flag_before_the_backend_starts_and_import_does_not():
    import os
    import subprocess
    import sys

    import jaxlib

    from granjax._xla import FLAGS, TESTED, _version

    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "GRANJAX_XLA_DEFAULTS")}
    for call, expected in (("", False), ("granjax.configure_runtime(compilation_cache=False); ",
                                         TESTED[0] <= _version(jaxlib.__version__)[:2] < TESTED[1])):
        code = (f"import os, granjax, jax.numpy as jnp; {call}print(float(jnp.ones(3).sum())); "
                "print(os.environ.get('XLA_FLAGS', ''))")
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout
        total, flags = (out.splitlines() + [""])[:2]
        assert float(total) == 3.0
        assert all((setting in flags) == expected for _, setting in FLAGS), (call, flags)


def test_leaf_jit_takes_numbers_as_inputs_and_keys_on_everything_else():
    """The driver's dispatch (granjax._jit.leaf_jit): a Python number, a NumPy
    scalar and a jax array of one shape are one input; a string or another structure is a
    new program."""
    import equinox as eqx

    from granjax._jit import leaf_jit

    class Box(eqx.Module):
        a: object
        tag: str = eqx.field(static=True, default="x")

    traces = []

    def f(box, scale):
        traces.append(None)
        return box.a * scale if box.tag == "x" else -box.a * scale

    g = leaf_jit(f)
    assert float(g(Box(2.0), 3)) == 6.0
    assert float(g(Box(np.float64(5.0)), jnp.asarray(2.0, dtype=float))) == 10.0
    assert float(g(Box(jnp.asarray(1.5, dtype=float)), 4.0)) == 6.0
    assert len(traces) == 1
    assert float(g(Box(2.0, tag="y"), 3.0)) == -6.0  # a static field: a new program
    assert float(g(Box(2.0), (3.0,)[0])) == 6.0 and len(traces) == 2
    g(Box(np.ones(2)), 1.0)  # a new shape: jax's own retrace
    assert len(traces) == 3
    h = leaf_jit(lambda name, x: x + len(name))  # a non-numeric leaf keys the program
    assert float(h("ab", 1.0)) == 3.0 and float(h("abc", 1.0)) == 4.0


def test_a_laws_parameter_table_is_built_once_and_handed_out_as_a_copy():
    law = gj.EvesqueIsotropic()
    t1 = law.parameter_table()
    t1.pop("M")
    assert "M" in law.parameter_table() and "M" in gj.EvesqueIsotropic().parameter_table()
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.02"))
    assert prog.structural() is prog.structural()


def test_a_number_in_a_users_law_stays_static_configuration():
    """A law is configuration: a Python number in its fields may set a shape (it was
    static under eqx.filter_jit and stays so under the driver's leaf_jit)."""
    import equinox as eqx

    from granjax._jit import leaf_jit

    class Law(eqx.Module):
        n: int = 3

    g = leaf_jit(lambda law, x: x * jnp.ones(law.n), static_numbers=(0,))
    assert g(Law(), 2.0).shape == (3,) and g(Law(n=4), 2).shape == (4,)


def test_running_an_exported_program_imports_no_diffrax(tmp_path):
    """diffrax and optimistix are imported where a program is traced: a warm `granjax
    simulate` (the exported program read back) never pays their 0.4 s of import."""
    import os
    import subprocess
    import sys

    from pathlib import Path

    example = Path(__file__).resolve().parents[1] / "examples" / "drained_triaxial.toml"
    code = ("import sys; from granjax._cli import main; "
            f"assert main(['simulate', {str(example)!r}, '-o', {str(tmp_path / 'out.csv')!r}]) == 0; "
            "print('diffrax' in sys.modules, 'optimistix' in sys.modules)")
    env = dict(os.environ, GRANJAX_CACHE_DIR=str(tmp_path / "cache"), JAX_DISABLE_MOST_OPTIMIZATIONS="1")
    first = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert first.stdout.split()[-2:] == ["True", "True"]  # traced and exported
    second = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    assert second.stdout.split()[-2:] == ["False", "False"]


def test_a_reports_version_table_imports_neither_diffrax_nor_optax():
    """A warm calibration runs exported programs only; the versions its report names
    come from the packages' metadata, so writing them imports neither diffrax (0.4-1.4 s)
    nor optax."""
    import subprocess
    import sys

    code = ("import sys; from granjax.calibration._report import _versions; v = _versions(); "
            "print('diffrax' in sys.modules, 'optax' in sys.modules, v['diffrax'], v['optax'])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out[:2] == ["False", "False"], out
    import diffrax
    from importlib.metadata import version

    assert out[2:] == [diffrax.__version__, version("optax")]


def test_eager_residuals_at_new_parameter_values_trace_nothing_again():
    """``gj.residuals`` called eagerly (a research loop, finite differences) runs a group's
    tests by one compiled loop whose inputs are the parameters: new values, as Python
    numbers or arrays, trace nothing again (a loop over the tests that closed over the
    parameters traced, lowered and compiled once per value)."""
    from granjax.calibration._demo import demo_recipe

    traces = []

    def nu_fn(params, sigma):
        traces.append(1)
        return sigma[0] / (2.0 * (1.0 + params["M"]) * sigma[2])

    law = gj.EvesqueIsotropic(nu_law=gj.CallableNu(fn=nu_fn))
    groups = gj.prepare_tests(demo_recipe().validate, 10)
    r0 = gj.residuals(law, P, groups)
    n = len(traces)
    assert n > 0
    r1 = gj.residuals(law, dict(P, M=2.1), groups)
    r2 = gj.residuals(law, dict(P, M=jnp.asarray(2.2)), groups)
    assert len(traces) == n, "a new parameter value traced the group's loop again"
    assert np.all(np.isfinite(r1)) and not np.array_equal(r0, r1) and not np.array_equal(r1, r2)


def test_a_prediction_simulates_each_group_once():
    """A law predicted, not fitted (a report's comparison): its loss and its evaluation
    come from one run of each group, so it compiles no more driver programs than the
    evaluation alone (its loss once ran the fitted tests again, in a program of its own)."""
    import jax

    from granjax.calibration._demo import demo_recipe
    from granjax.calibration._evaluate import evaluate

    def law():  # a new law function each time: new programs, compiled in the test
        return gj.EvesqueIsotropic(nu_law=gj.CallableNu(fn=lambda p, s: s[0] / (2.0 * (1.0 + p["M"]) * s[2])))

    compiled = []

    def listen(event, duration, fun_name=None, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration" and fun_name in ("jit(flat)", "jit(simulate_group)"):
            compiled.append(fun_name)  # a vmapped driver call, a group's simulation

    cfg = demo_recipe()
    drained, undrained = cfg.data[:2], cfg.validate[:1]
    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        evaluate(law(), P, drained, undrained)
        alone = len(compiled)
        res = gj.prediction(law(), P, drained, predict=undrained)
        predicted = len(compiled) - alone
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert alone == 2 and predicted == alone  # the drained group and the undrained one
    r = gj.residuals(gj.EvesqueIsotropic(), P, res.groups)
    assert res.loss == pytest.approx(float(r @ r), rel=1e-9)


_UNCONFIGURED_USER = """
import sys, jax, jax.numpy as jnp, numpy as np
import granjax as gj
law = gj.EvesqueIsotropic()
P = law.default_params()
prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.01"))
s0 = gj.initial_state(p=100.0, e=0.8)
opts = gj.Options(n_save=5)
def loss(M):
    return jnp.sum(gj.simulate(law, dict(P, M=M), prog, s0, opts).q ** 2)
sweep = gj.make_sweep(law, P, prog, {"p": 100.0, "e": 0.8}, ["initial.e"], ["peak_eta"], opts)
peaks = gj.evaluate_sweep(sweep, np.array([[0.75], [0.8]]), chunk=2)[0].ravel().tolist()
print(float(loss(2.0)), *peaks)
# an eager grad: the "auto" rule's Jacobian program is called from outside any trace;
# inside the user's own jit the calls stay plain jits
print(float(jax.grad(loss)(2.0)), float(jax.jit(loss)(2.0)))
"""


def test_a_library_users_eager_calls_compile_with_the_measured_settings_without_xla_flags(tmp_path):
    """A user who never calls configure_runtime still gets the command line's XLA
    settings, per program, on granjax's calls made outside any trace (an eager simulate,
    a sweep, the Jacobian an eager ``jax.grad`` computes under ``adjoint="auto"``);
    ``XLA_FLAGS`` itself is left alone. Inside the user's own jit, jax.jit takes no
    options (it raises on a nested one): those calls run, as plain jits."""
    import os
    import subprocess
    import sys

    import jaxlib

    from granjax._xla import TESTED, _version

    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "GRANJAX_XLA_DEFAULTS")}
    env["XLA_FLAGS"] = f"--xla_dump_to={tmp_path}"
    r = subprocess.run([sys.executable, "-c", _UNCONFIGURED_USER], capture_output=True, text=True, env=env,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    out = [np.array(line.split(), dtype=float) for line in r.stdout.splitlines()[:2]]
    assert np.all(np.isfinite(out[0])) and np.all(np.isfinite(out[1]))
    np.testing.assert_allclose(out[1][1], out[0][0], rtol=1e-12)  # the user's jit: the eager value
    # the driver's programs (a loop in their optimised HLO), by their XLA debug options
    programs = []
    for opts in sorted(tmp_path.glob("*.debug_options")):
        hlo = tmp_path / (opts.name[: -len(".debug_options")] + ".cpu_after_optimizations.txt")
        if hlo.exists() and " while(" in hlo.read_text():
            programs.append(opts.read_text())
    with_settings = [t for t in programs if "xla_cpu_use_fusion_emitters: false" in t
                     and "xla_cpu_experimental_ynn_fusion_type: LIBRARY_FUSION_TYPE_DOT" in t]
    expected = 3 if TESTED[0] <= _version(jaxlib.__version__)[:2] < TESTED[1] else 0
    # the eager simulate, the sweep's batch and grad's Jacobian; the user's jit's is plain
    assert len(with_settings) >= expected and len(programs) > len(with_settings), programs


def test_the_per_program_settings_leave_out_what_xla_flags_names_and_untested_jaxlibs():
    from granjax._xla import FLAGS, SETTINGS, compiler_options as options

    # a setting without a per-program form (XLA reads it from XLA_FLAGS only) is left out
    every = {name: option for name, _, option in SETTINGS if option is not None}
    assert len(every) == 2 and options({}, "0.10.2") == every
    assert options({"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}, "0.10.2") == every
    # a flag in XLA_FLAGS (configure_runtime's, or the user's own setting) wins
    assert options({"XLA_FLAGS": "--xla_cpu_use_fusion_emitters=true"}, "0.10.2") == {
        SETTINGS[1][0]: SETTINGS[1][2]}
    assert options({"XLA_FLAGS": " ".join(setting for _, setting in FLAGS)}, "0.10.2") == {}
    assert options({"GRANJAX_XLA_DEFAULTS": "0"}, "0.10.2") == {}
    for version in ("0.9.2", "0.11.0", "1.0.0"):  # XLA rejects an option it does not know
        assert options({}, version) == {}


def _count_scan_transforms(fn, *args):
    """How many times JAX transforms the body of the undrained stage's scan (its two row
    sets: ``length=2``) while tracing ``fn``: by ``jvp`` and by ``vmap``."""
    import collections
    import sys

    import jax
    from jax._src.interpreters import ad, batching

    counts = collections.Counter()
    originals = {"jvp": (ad, "jvp_jaxpr", "_scan_jvp"), "vmap": (batching, "batch_jaxpr", "_scan_batching_rule")}

    def counting(kind, original, caller):
        def wrapped(jaxpr, *a, **k):
            frame = sys._getframe(1)
            if frame.f_code.co_name == caller and frame.f_locals.get("length") == 2:
                counts[kind] += 1
            return original(jaxpr, *a, **k)
        return wrapped

    saved = {kind: getattr(module, name) for kind, (module, name, _) in originals.items()}
    try:
        for kind, (module, name, caller) in originals.items():
            setattr(module, name, counting(kind, saved[kind], caller))
        jax.jit(fn).trace(*args)
    finally:
        for kind, (module, name, _) in originals.items():
            setattr(module, name, saved[kind])
    return counts


def test_a_stage_scan_is_transformed_once_by_jvp_and_once_by_vmap():
    """JAX differentiates and batches a ``lax.scan`` by a fixed point over its carry: it
    transforms the body again each time the body's outputs are perturbed (or batched)
    where its initial carry was not. The undrained stage's carry starts unperturbed and
    unbatched (its start time, the initial state, the flags), so its body, a whole
    diffeqsolve, was transformed twice by ``jvp`` and twice by ``vmap``
    (``granjax.driver._scan.transformed_like``)."""
    import jax

    prog = gj.program(gj.undrained(1e-3, "eps1 >= 0.05"))
    opts = gj.Options(adjoint="forward")

    def q(M):
        return gj.simulate(LAW, dict(P, M=M), prog, S0, opts).q

    assert _count_scan_transforms(lambda M: jax.jvp(q, (M,), (1.0,))[1], 2.0)["jvp"] == 1
    assert _count_scan_transforms(jax.vmap(q), jnp.linspace(1.8, 2.2, 3))["vmap"] == 1
    # and the derivative through it is the same
    h = 1e-6
    d = jax.jvp(lambda M: jnp.sum(q(M)), (2.0,), (1.0,))[1]
    fd = (jnp.sum(q(2.0 + h)) - jnp.sum(q(2.0 - h))) / (2 * h)
    np.testing.assert_allclose(float(d), float(fd), rtol=1e-5)


#: The drained forward program's fusions (most of them run once per step or per
#: Runge-Kutta stage; each is a kernel call of its own in a batch's loops, which XLA:CPU
#: does not compile as one function): today's count and a small margin, so that a change
#: adding kernels to every step fails here. The speed target is 100 or fewer
#: (benchmarks/RESULTS.md says what stands in its way).
DRAINED_KERNELS = 224


def test_the_drained_program_stays_within_its_kernel_budget():
    import jax

    opts = gj.Options(rtol=1e-6, atol=1e-8, n_save=101)
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.2"))
    f = jax.jit(lambda M: gj.simulate(LAW, dict(P, M=M), prog, S0, opts).q)
    text = f.lower(2.0).compile().as_text()
    kernels = sum(" fusion(" in line for line in text.splitlines())
    assert 0 < kernels <= DRAINED_KERNELS, kernels


def _require_one_function_loops():
    """Skip where this process's XLA_FLAGS lack the command line's small-loop setting
    (``GRANJAX_XLA_DEFAULTS=0``, a flag of the user's, or an untested jaxlib)."""
    import os

    from granjax._xla import small_loop_setting

    if small_loop_setting() not in os.environ.get("XLA_FLAGS", ""):
        pytest.skip("XLA_FLAGS lacks the small-loop setting (GRANJAX_XLA_DEFAULTS=0, a flag of the user's, "
                    "or an untested jaxlib)")


def test_a_single_paths_loops_compile_as_one_function_each_and_a_batchs_do_not():
    """The suite's XLA settings are the command line's (granjax._xla): a single path's
    step loop, the stage loop inside it and the event's root finder are each compiled
    into one function (no call per fused kernel); a batch of 256 lanes moves more bytes a
    trip than the threshold, and its loops keep their kernels (one function runs on one
    thread)."""
    import jax

    from benchmarks.programs import hoisted_loops

    _require_one_function_loops()
    opts = gj.Options(rtol=1e-6, atol=1e-8, n_save=101)
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.2"))

    def q(e):
        return gj.simulate(LAW, P, prog, gj.initial_state(p=100.0, e=e), opts).q

    single = hoisted_loops(jax.jit(q).lower(0.72).compile().as_text())
    assert {"step_loop", "stage_loop", "root_find"} <= set(single), single
    batch = hoisted_loops(jax.jit(jax.vmap(q)).lower(jnp.linspace(0.65, 0.95, 256)).compile().as_text())
    assert not {"step_loop", "stage_loop"} & set(batch), batch


@pytest.mark.slow
@pytest.mark.parametrize("name", ["evesque", "mcc", "hypoplastic", "hypoplastic_igs"])
def test_a_laws_multi_parameter_jacobian_compiles_its_loops_as_one_function(name):
    """A forward-mode Jacobian in several parameters batches the right-hand side's
    products over its tangents; written as ``@``, a rate law's became YNNPACK ``dot``
    kernels (library calls), and XLA:CPU does not compile a loop holding one as one
    function: the hypoplastic laws' Jacobians kept a call per kernel (2.8 times as slow).
    The laws' products are written out (granjax.laws._response._mv)."""
    import jax

    from benchmarks.programs import hoisted_loops

    _require_one_function_loops()
    law = gj.make_law(name)
    params = law.default_params()
    names = [k for k in params if k != "p_ref"][:3]
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.05"))
    opts = gj.Options(n_save=11, adjoint="forward")

    def q(theta):
        return gj.simulate(law, dict(params, **dict(zip(names, theta))), prog, gj.initial_state(p=100.0, e=0.75),
                           opts).q

    theta = jnp.array([float(params[k]) for k in names])
    loops = hoisted_loops(jax.jit(jax.jacfwd(q)).lower(theta).compile().as_text())
    assert {"step_loop", "stage_loop"} <= set(loops), loops


def test_a_program_run_once_compiles_without_llvms_passes_where_the_process_keeps_them(tmp_path):
    """An evaluation's trajectories run once: where the process compiles with XLA's passes
    (a user's, the command line's; the suite's process compiles without them), their
    program is compiled without LLVM's (granjax._xla.ONE_RUN), the plain way and from an
    exported program, with the same results to round-off, while a program that runs many
    times (an uncertainty's bands) keeps them. Where the passes are off everywhere, a
    program run once is the program any other call compiles."""
    import jax

    from granjax._runtime import _export
    from granjax._xla import ONE_RUN
    from granjax.calibration._demo import demo_dir
    from granjax.calibration._programs import FIT_OPTIONS, prepare_tests
    from granjax.calibration._residuals import simulate_group_compiled

    from _once import compile_options_seen

    def law():  # a new law function each time: new programs, compiled in the test
        return gj.EvesqueIsotropic(nu_law=gj.CallableNu(fn=lambda p, s: s[0] / (2.0 * (1.0 + p["M"]) * s[2])))

    (g,) = prepare_tests(gj.read_csv_tests(demo_dir() / "demo_drained.csv", "drained", test_id="test_id")[:1], 10)
    one_run = dict(ONE_RUN)
    before = jax.config.values["jax_disable_most_optimizations"]
    try:
        jax.config.update("jax_disable_most_optimizations", False)
        user = law()
        with compile_options_seen() as seen:
            once = simulate_group_compiled(user, P, g, FIT_OPTIONS, once=True)
            many = simulate_group_compiled(user, P, g, FIT_OPTIONS)
        runs = [options for name, options in seen if name == "jit_simulate_group"]
        assert len(runs) == 2 and one_run.items() <= runs[0].items() and not one_run.keys() & runs[1].keys()
        try:  # the command line's way: an exported program of granjax's own law
            _export.enable_exports(tmp_path)
            with compile_options_seen() as seen:
                exported = simulate_group_compiled(LAW, P, g, FIT_OPTIONS, once=True)
        finally:
            _export._EXPORTS.clear()
        assert any(one_run.items() <= options.items() for _, options in seen), seen
        plain = simulate_group_compiled(LAW, P, g, FIT_OPTIONS)
    finally:
        jax.config.update("jax_disable_most_optimizations", before)
    for a, b in ((once, many), (exported, plain)):
        np.testing.assert_allclose(np.asarray(a.q), np.asarray(b.q), rtol=1e-9, atol=1e-9)
        assert np.all(np.asarray(a.status) == 0)
    # the passes off everywhere (the suite's process): one program for both
    jax.config.update("jax_disable_most_optimizations", True)
    try:
        suite = law()
        with compile_options_seen() as seen:
            simulate_group_compiled(suite, P, g, FIT_OPTIONS)
            simulate_group_compiled(suite, P, g, FIT_OPTIONS, once=True)
        assert [name for name, _ in seen].count("jit_simulate_group") == 1
    finally:
        jax.config.update("jax_disable_most_optimizations", before)


def test_scores_and_a_predictions_runs_compile_for_one_run():
    """Every group simulation of a prediction, of its evaluation and of scores asks for a
    program compiled for one run (a fit's evaluation too: the demo job's test,
    tests/test_calibration_fits.py; the uncertainty's bands do not:
    tests/test_uncertainty.py), and so does the evaluation's model at each group's
    points, which nothing runs again."""
    from granjax.calibration import _evaluate
    from granjax.calibration._demo import demo_recipe

    from _once import once_asked, once_used

    cfg = demo_recipe()
    drained, undrained = cfg.data[:2], cfg.validate[:1]
    with once_asked() as asked, once_used(_evaluate, "_model_at_points_jit") as at_points:
        gj.prediction(LAW, P, drained, predict=undrained)
        gj.scores(LAW, P, undrained)
    assert len(asked) >= 3 and all(once for _, once in asked), asked
    assert len(at_points) >= 2 and all(at_points), at_points
