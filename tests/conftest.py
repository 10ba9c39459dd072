import os
from pathlib import Path

# The suite runs granjax's programs as the command line does, with equinox's run-time
# checks as NaN (granjax/_runtime/_checks.py): no host callback in a derivative, so the xdist
# workers and the subprocesses share every compiled program through the cache.
# (Before equinox is imported: it reads the setting once. The default mode is tested in a
# subprocess, tests/test_aot.py.)
os.environ.setdefault("EQX_ON_ERROR", "nan")

# The suite compiles about 140 distinct driver programs (seconds each) and runs most of
# them for milliseconds, so it builds them without XLA's optimisation passes (about 20 %
# less compile time; the same programs, so the same results to round-off). The setting
# is in the environment, before JAX is imported, so that every subprocess a test starts
# (the command line, the wheel install's demo, the multi-device sweep) compiles the same
# way and shares the workers' cache entries (the setting is part of the cache key).
# Benchmarks and users' runs keep the passes; GRANJAX_TEST_XLA_OPT=1 runs the suite with
# them; a test that needs the other setting passes it to its subprocess.
_NO_XLA_PASSES = os.environ.get("GRANJAX_TEST_XLA_OPT", "0") != "1"
if _NO_XLA_PASSES:
    os.environ["JAX_DISABLE_MOST_OPTIMIZATIONS"] = "1"

import jax
import pytest

jax.config.update("jax_enable_x64", True)
if _NO_XLA_PASSES:  # also where a pytest plugin imported JAX before this file
    jax.config.update("jax_disable_most_optimizations", True)

ROOT = Path(__file__).resolve().parents[1]

# The tests and the command line they run (in process or in a subprocess) keep their
# compiled and exported programs here, not in the user's cache: the xdist workers and the
# subprocesses share what one of them compiled (granjax/_runtime/_cache.py).
os.environ.setdefault("GRANJAX_CACHE_DIR", str(ROOT / ".pytest_cache" / "granjax-cache"))

import granjax  # noqa: E402
from granjax._runtime._cache import release_if_near_map_limit  # noqa: E402

# the command line's runtime in the suite's own process too: XLA:CPU's classic emitters
# and the shared compilation cache (equinox's mode is set above, by the environment)
granjax.configure_runtime(exports=False, nan_checks=False)


def kfs_dir() -> Path:
    return Path(os.environ.get("GRANJAX_KFS_DIR", ROOT.parent / "shared" / "data" / "kfs"))


@pytest.fixture(scope="session")
def kfs():
    """The Karlsruhe fine sand data: fail (not skip) in CI when it is missing."""
    d = kfs_dir()
    if not (d / "tests_meta.csv").exists():
        if os.environ.get("CI"):
            pytest.fail(f"GRANJAX_KFS_DIR={d} has no KFS data (tests_meta.csv); CI must provide it")
        pytest.skip(f"KFS data not found at {d}; set GRANJAX_KFS_DIR")
    return d


# --- XLA compilations of this process, counted (benchmarks/: suite_benchmark) ------------
_COMPILES = [0]
# GRANJAX_TEST_PROFILE=<folder>: one JSON line per test and worker, with its XLA compile
# lowering and tracing seconds, its compilations (loads from the cache included) and the cache's hits (what a
# fixture set of shared program structures would save: benchmarks/README.md)
_PROFILE = {"compile_s": 0.0, "lower_s": 0.0, "trace_s": 0.0, "compiles": 0, "cache_hits": 0}


def _count_compile(event, duration, **kwargs):
    if event == "/jax/core/compile/backend_compile_duration":
        _COMPILES[0] += 1
        _PROFILE["compiles"] += 1
        _PROFILE["compile_s"] += duration
    elif event == "/jax/core/compile/jaxpr_to_mlir_module_duration":
        _PROFILE["lower_s"] += duration
    elif event == "/jax/core/compile/jaxpr_trace_duration":
        _PROFILE["trace_s"] += duration


def _count_event(event, **kwargs):
    if event == "/jax/compilation_cache/cache_hits":
        _PROFILE["cache_hits"] += 1


jax.monitoring.register_event_duration_secs_listener(_count_compile)
jax.monitoring.register_event_listener(_count_event)

# With GRANJAX_TEST_PROFILE, also one JSON line per compiled module: its cache key, module
# name, the test that met it, whether the cache served it and its compile seconds. A key
# that several tests or processes meet is a structure they share (what a fixture set
# saves, and what it could save more).
_CURRENT = {"test": None}


def _log_cache_keys(folder):
    import json

    from jax._src import compiler

    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    path = Path(folder, f"keys-{worker}.jsonl")
    read, write = compiler._cache_read, compiler._cache_write

    def _read(module_name, cache_key, *a, **k):
        got = read(module_name, cache_key, *a, **k)
        with open(path, "a") as f:
            f.write(json.dumps({"test": _CURRENT["test"], "module": module_name, "key": cache_key,
                                "hit": got[0] is not None}) + "\n")
        return got

    def _write(cache_key, compile_time_secs, module_name, *a, **k):
        with open(path, "a") as f:
            f.write(json.dumps({"test": _CURRENT["test"], "module": module_name, "key": cache_key,
                                "compile_s": compile_time_secs}) + "\n")
        return write(cache_key, compile_time_secs, module_name, *a, **k)

    compiler._cache_read, compiler._cache_write = _read, _write


if os.environ.get("GRANJAX_TEST_PROFILE"):
    Path(os.environ["GRANJAX_TEST_PROFILE"]).mkdir(parents=True, exist_ok=True)  # the folder may be new
    _log_cache_keys(os.environ["GRANJAX_TEST_PROFILE"])


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _CURRENT["test"] = item.nodeid  # its fixtures' compilations included
    yield
    _CURRENT["test"] = None


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item):
    folder = os.environ.get("GRANJAX_TEST_PROFILE")
    if not folder:
        yield
        return
    import json
    import time

    before, t0 = dict(_PROFILE), time.perf_counter()
    yield
    row = {"test": item.nodeid, "wall_s": time.perf_counter() - t0}
    row.update({k: _PROFILE[k] - before[k] for k in _PROFILE})
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    with open(Path(folder, f"profile-{worker}.jsonl"), "a") as f:
        f.write(json.dumps(row) + "\n")


def pytest_sessionfinish(session, exitstatus):
    folder = os.environ.get("GRANJAX_COUNT_COMPILES")
    if folder:
        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        Path(folder, f"compiles-{worker}.txt").write_text(str(_COMPILES[0]))


# --- memory maps: XLA:CPU maps ~900 regions per compiled driver program and unmaps them
# only when the executable is freed; a worker that compiles ~70 programs would reach
# Linux's default vm.max_map_count (65530) and XLA abort the process. Free the compiled
# programs when a worker gets near the limit (they come back from the disk cache).
@pytest.fixture(autouse=True)
def _bounded_memory_maps():
    yield
    release_if_near_map_limit()
