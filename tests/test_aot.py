"""The command line's exported programs (granjax/_runtime/_export.py) and the compilation cache."""

import numpy as np
import pytest

import granjax as gj
from granjax._runtime._export import simulate_exported
from granjax._runtime._cache import cache_dir
from granjax.driver._simulate import num_traces

LAW = gj.EvesqueIsotropic()
P = LAW.default_params()
S0 = gj.initial_state(p=100.0, e=0.7)
OPT = gj.Options(rtol=1e-6, atol=1e-8)


def test_exported_program_equals_simulate_and_a_second_structure_twin_traces_nothing(tmp_path):
    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.03"))
    ref = gj.simulate(LAW, P, prog, S0, OPT).columns()
    first = simulate_exported(LAW, P, prog, S0, OPT, folder=tmp_path).columns()
    assert len(list(tmp_path.glob("export-*.bin"))) == 1
    for k in ref:
        np.testing.assert_allclose(first[k], ref[k], rtol=1e-12, atol=1e-12, err_msg=k)
    n0 = num_traces()
    # same structure, other preset, numbers and stop quantity: read back, not traced
    other = gj.program(gj.drained_extension(2e-3, "q <= -40"))
    got = simulate_exported(LAW, dict(P, M=2.2), other, gj.initial_state(p=80.0, e=0.75), OPT, folder=tmp_path)
    assert num_traces() == n0
    assert len(list(tmp_path.glob("export-*.bin"))) == 1
    want = gj.simulate(LAW, dict(P, M=2.2), other, gj.initial_state(p=80.0, e=0.75), OPT)
    np.testing.assert_allclose(np.asarray(got.sigma), np.asarray(want.sigma), rtol=1e-12)
    assert abs(float(gj.check(got).final("q")) + 40.0) < 1e-6


def test_a_damaged_entry_is_exported_afresh(tmp_path):
    from granjax._runtime import _export as _aot

    prog = gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.01"))
    simulate_exported(LAW, P, prog, S0, OPT, folder=tmp_path)
    (entry,) = tmp_path.glob("export-*.bin")
    entry.write_bytes(b"not a program")
    _aot._LOADED.clear()  # as a new process: the program is read from its file
    tr = simulate_exported(LAW, P, prog, S0, OPT, folder=tmp_path)
    assert abs(float(gj.check(tr).final("eps1")) - 0.01) < 1e-9
    assert entry.read_bytes() != b"not a program"


def test_cache_folder_is_keyed_by_versions_and_can_be_turned_off(monkeypatch, tmp_path):
    import jax

    monkeypatch.setenv("GRANJAX_CACHE_DIR", str(tmp_path))
    assert cache_dir().parent == tmp_path and jax.__version__ in cache_dir().name
    monkeypatch.setenv("GRANJAX_CACHE_DIR", "off")
    assert cache_dir() is None


def test_a_fit_groups_trajectories_from_an_exported_program(tmp_path):
    """The report's and the scores' batched trajectories (granjax.calibration._evaluate) come from
    an exported program where the command line enabled exports: the same numbers, and a
    second call of that structure traces nothing."""
    from granjax._runtime import _export as _aot
    from granjax.calibration._programs import FIT_OPTIONS, prepare_tests
    from granjax.calibration._residuals import simulate_group_compiled
    from granjax.calibration._demo import demo_dir

    tests = gj.read_csv_tests(demo_dir() / "demo_drained.csv", "drained", test_id="test_id")[:2]
    (g,) = prepare_tests(tests)
    ref = simulate_group_compiled(LAW, P, g, FIT_OPTIONS)
    try:
        _aot.enable_exports(tmp_path)
        first = simulate_group_compiled(LAW, P, g, FIT_OPTIONS)
        (entry,) = tmp_path.glob("export-simulate_group-*.bin")
        n0 = num_traces()
        again = simulate_group_compiled(LAW, dict(P, M=2.1), g, FIT_OPTIONS)
        assert num_traces() == n0 and entry.exists()
    finally:
        _aot._EXPORTS.clear()
    np.testing.assert_allclose(np.asarray(first.q), np.asarray(ref.q), rtol=1e-12, atol=1e-9)
    assert np.all(np.asarray(first.status) == 0)
    plain = simulate_group_compiled(LAW, dict(P, M=2.1), g, FIT_OPTIONS)
    np.testing.assert_allclose(np.asarray(again.q), np.asarray(plain.q), rtol=1e-12, atol=1e-9)


def test_the_cache_is_trimmed_least_recently_used_first_and_jax_scans_nothing(tmp_path):
    """granjax sets no JAX size limit (whose eviction scans the folder on every write)
    and trims the folder itself when the cache is enabled: the least recently used
    entries go, JAX's and granjax's exports alike, until it fits."""
    import os
    import time

    from granjax._runtime._cache import trim

    now = time.time()
    for i in range(6):
        (tmp_path / f"k{i}-cache").write_bytes(bytes(1000))
        (tmp_path / f"k{i}-atime").write_bytes(b"0")
        os.utime(tmp_path / f"k{i}-cache", (now - 100 + i, now - 100 + i))
    (tmp_path / "export-simulate-x.bin").write_bytes(bytes(1000))
    os.utime(tmp_path / "export-simulate-x.bin", (now - 200, now - 200))  # the oldest
    (tmp_path / "other.txt").write_text("kept: not an entry")
    assert trim(tmp_path, 4500) == 3
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == ["k2-atime", "k2-cache", "k3-atime", "k3-cache", "k4-atime", "k4-cache", "k5-atime", "k5-cache",
                    "other.txt"]
    assert trim(tmp_path, 0) == 0 and trim(tmp_path, 10**9) == 0


def test_a_fits_residual_jacobian_is_exported_and_a_second_fit_traces_nothing(tmp_path):
    """A fit's forward-mode residual Jacobian held a host callback (optimistix checks the
    linear solve of the event time's derivative with one): JAX's compilation cache never
    kept it and it could not be exported, so every ``granjax calibrate`` traced and
    compiled it afresh. Traced with equinox's checks as NaN (granjax/_runtime/_checks.py) it is
    exported where the command line enables exports; a second fit of that structure
    traces nothing, and the numbers are a plain fit's."""
    from granjax._runtime import _export as _aot
    from granjax.calibration._demo import demo_dir

    tests = gj.read_csv_tests(demo_dir() / "demo_drained.csv", "drained", test_id="test_id")[:2]
    kw = dict(free=("M",), max_iter=2, log=None, evaluate_tests=False)
    ref = gj.fit(LAW, tests, **kw)
    try:
        _aot.enable_exports(tmp_path)
        first = gj.fit(LAW, tests, **kw)
        (entry,) = tmp_path.glob("export-residuals_and_jacobian-*.bin")
        n0 = num_traces()
        gj.fit(LAW, tests, start={"M": 2.0}, **kw)
        assert num_traces() == n0 and entry.exists()
    finally:
        _aot._EXPORTS.clear()
    for k in kw["free"]:
        np.testing.assert_allclose(first.params[k], ref.params[k], rtol=1e-12)
        np.testing.assert_allclose(first.se[k], ref.se[k], rtol=1e-9)


_CALLBACK_PROBE = """
import jax, jax.numpy as jnp, granjax as gj
from granjax._runtime._checks import prefer_nan_checks
print(prefer_nan_checks())
law, opts = gj.EvesqueIsotropic(), gj.Options(n_save=11, adjoint="forward")
P, prog = law.default_params(), gj.program(gj.drained_triaxial(1e-3, "eps1 >= 0.05"))
loss = lambda m: jnp.sum(gj.simulate(law, dict(P, M=m), prog, gj.initial_state(p=100.0, e=0.7), opts).q)
print("callback" in jax.jit(jax.jacfwd(loss)).lower(2.0).as_text())
"""


@pytest.mark.slow
def test_nan_checks_leave_no_host_callback_in_a_derivative_and_a_users_mode_wins():
    """The reason for granjax/_runtime/_checks.py, asserted in fresh processes (the suite itself
    runs with ``EQX_ON_ERROR=nan``): in equinox's default mode (here set explicitly, so
    :func:`prefer_nan_checks` leaves it) a ``jacfwd`` through the driver holds a host
    callback; after :func:`prefer_nan_checks` it holds none."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "EQX_ON_ERROR"}
    for extra, expected in (({}, ["True", "False"]), ({"EQX_ON_ERROR": "raise"}, ["False", "True"])):
        out = subprocess.run([sys.executable, "-c", _CALLBACK_PROBE], env=dict(env, **extra),
                             capture_output=True, text=True)
        assert out.returncode == 0, out.stderr[-3000:]
        assert out.stdout.split() == expected, (extra, out.stdout)
