"""The test suite, profiled: a pytest plugin that ``tests/conftest.py`` loads where
``GRANJAX_TEST_PROFILE`` or ``GRANJAX_COUNT_COMPILES`` is set (benchmarks/README.md).

- ``GRANJAX_COUNT_COMPILES=<folder>``: each worker writes its XLA compilations to
  ``compiles-<worker>.txt`` (``python -m benchmarks``' suite row).
- ``GRANJAX_TEST_PROFILE=<folder>``: one JSON line per test and worker (wall seconds, XLA
  compile, lowering and tracing seconds, compilations and compilation-cache hits), and one
  per compiled module (its cache key, the test that met it, whether the cache served it).
"""

import os
from pathlib import Path

import jax
import pytest

# --- XLA compilations of this process, counted --------------------------------------------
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
