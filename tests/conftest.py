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


# The benchmarks' profiling of the suite (GRANJAX_TEST_PROFILE, GRANJAX_COUNT_COMPILES):
# a plugin of benchmarks/, loaded only where asked for.
if os.environ.get("GRANJAX_TEST_PROFILE") or os.environ.get("GRANJAX_COUNT_COMPILES"):
    import sys

    sys.path.insert(0, str(ROOT))
    pytest_plugins = ["benchmarks.suite_profile"]


# --- memory maps: XLA:CPU maps ~900 regions per compiled driver program and unmaps them
# only when the executable is freed; a worker that compiles ~70 programs would reach
# Linux's default vm.max_map_count (65530) and XLA abort the process. Free the compiled
# programs when a worker gets near the limit (they come back from the disk cache).
@pytest.fixture(autouse=True)
def _bounded_memory_maps():
    yield
    release_if_near_map_limit()
