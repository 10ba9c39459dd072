"""A persistent XLA compilation cache for the command line and the tests.

Compiling a driver program takes seconds; running it takes milliseconds. The command
line therefore keeps JAX's compiled executables on disk, in a folder keyed by the
jax and jaxlib versions (a new JAX never reads an old entry):

    $GRANJAX_CACHE_DIR, else $XDG_CACHE_HOME/granjax, else ~/.cache/granjax
        /jax-<jax version>-jaxlib-<jaxlib version>/

``GRANJAX_CACHE_DIR=off`` disables it. The library never turns it on by itself (a host
program owns its JAX configuration); call :func:`enable_compilation_cache` to.

**On by default since 2026-12-14** (``GRANJAX_COMPILATION_CACHE=0`` turns it off).
With jax/jaxlib 0.10.2 on CPU, XLA once aborted the process (``Fatal Python error:
Aborted``, no exception to catch) inside ``executable.serialize()`` while ``granjax paper``
wrote an entry (``jax/_src/compilation_cache.py``, ``put_executable_and_time``). The cause,
measured later: XLA:CPU maps ~900 memory regions per compiled driver program, and that
process had compiled enough programs to reach ``vm.max_map_count`` (65530); the write was
the allocation that failed, and a compile would have failed the same way.
:func:`release_if_near_map_limit` frees the in-memory executables before that (the tests
call it after every test, ``granjax paper`` between its parts), and since the driver
compiles one diffeqsolve per run of stages a process compiles far fewer, smaller
programs. ``granjax paper`` under ``python -X faulthandler`` with the cache on ran
cold (filling it) and warm (reading it, 62 s instead of about 160 s) with no abort.
The exported programs of :mod:`granjax._aot` (StableHLO, serialized by ``jax.export``)
sit in the same folder.

**Parallel writers.** JAX writes an entry with a plain ``write_bytes`` and reads it
with no lock unless the cache has a size limit; then both go through a file lock
(``filelock``), so two processes (CLI runs, test workers) never read half-written
entries. The limit (2 GiB by default, ``GRANJAX_CACHE_MAX_BYTES``) evicts the least
recently used entries.

**Eviction, amortised.** JAX's size-limited cache evicts on every write by listing
the whole folder and reading every entry's access time: a write costs O(entries), and a
process that compiles N programs pays O(N^2). Measured (jaxlib 0.10.2): 800 tiny
compiles took 22.3 s without the cache and 36.9 s writing into a size-limited one
(+18 ms a write), 21.8 s into an unlimited one; the suite writes about 1 800 entries.
:func:`enable_compilation_cache` therefore makes the scan run only when this process's
running total (the folder's size when it first wrote, plus what it has written since)
passes the limit. Writes keep JAX's file lock. What other processes write meanwhile is
not counted, so the folder can pass the limit by that much until a process starts
afresh and measures it again.

**What is cached.** Every compilation (no minimum compile time). Programs with host
callbacks are never cached by JAX; granjax's driver inserts none in a forward run (diffrax
runs with ``throw=False``; failures are status codes), and the command line keeps them out
of derivatives too (equinox's checks as NaN, :mod:`granjax._checks`).
"""

from __future__ import annotations

import os
from pathlib import Path

_ENABLED: list[str] = []


def switched_off(value: str | None) -> bool:
    """Whether an on/off environment setting (``GRANJAX_COMPILATION_CACHE``,
    ``GRANJAX_XLA_DEFAULTS``) says off: ``0``, ``off``, ``false`` or ``no``."""
    return value is not None and value.strip().lower() in ("0", "off", "false", "no")


def cache_dir(root: str | os.PathLike | None = None) -> Path | None:
    """The cache folder this JAX would use under ``root`` (default: the environment's,
    see above), or ``None`` when disabled."""
    import jax
    import jaxlib

    root = os.environ.get("GRANJAX_CACHE_DIR") if root is None else str(root)
    if root is not None and root.strip().lower() in ("off", "0", "none", "false", ""):
        return None
    if root is None:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        root = str(Path(base) / "granjax")
    return Path(root) / f"jax-{jax.__version__}-jaxlib-{jaxlib.__version__}"


def enable_compilation_cache(root: str | os.PathLike | None = None) -> Path | None:
    """Turn on JAX's persistent compilation cache in :func:`cache_dir` of ``root``, unless
    ``GRANJAX_COMPILATION_CACHE=0`` (see above).

    Returns the folder, or ``None`` when disabled or when the folder cannot be created
    (then everything still works, compiled afresh)."""
    import jax

    folder = cache_dir(root)
    if folder is None or switched_off(os.environ.get("GRANJAX_COMPILATION_CACHE")):
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    max_bytes = int(os.environ.get("GRANJAX_CACHE_MAX_BYTES", 2 * 1024**3))
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    jax.config.update("jax_compilation_cache_max_size", max_bytes)
    amortise_eviction()
    _ENABLED[:] = [str(folder)]
    return folder


def _entries_size(path: Path) -> int:
    total = 0
    for entry in Path(path).glob("*-cache"):
        try:
            total += entry.stat().st_size
        except OSError:  # evicted by another process meanwhile
            pass
    return total


def amortise_eviction() -> bool:
    """Make JAX's size-limited compilation cache scan its folder only when this
    process's running total passes the limit (module docstring), not on every write.
    Returns whether it is in place (``False`` where this JAX has no such cache)."""
    try:
        from jax._src import lru_cache
    except ImportError:  # pragma: no cover - a JAX without it: nothing to amortise
        return False
    cls = getattr(lru_cache, "LRUCache", None)
    full = getattr(cls, "_evict_if_needed", None)
    if full is None:  # pragma: no cover
        return False
    if getattr(full, "_granjax_amortised", False):
        return True
    tally: dict[str, list[int]] = {}  # folder -> [size when first seen, written since]

    def evict_if_needed(self, *, additional_size: int = 0) -> None:
        if not getattr(self, "eviction_enabled", False):
            return
        entry = tally.get(str(self.path))
        if entry is None:
            entry = tally[str(self.path)] = [_entries_size(self.path), 0]
        entry[1] += additional_size
        if entry[0] + entry[1] > self.max_size:
            full(self, additional_size=additional_size)
            entry[0], entry[1] = _entries_size(self.path), additional_size  # the write that follows

    evict_if_needed._granjax_amortised = True
    cls._evict_if_needed = evict_if_needed
    return True


def _n_maps() -> int:
    try:
        with open("/proc/self/maps") as fh:
            return sum(1 for _ in fh)
    except OSError:
        return 0


def _max_maps() -> int:
    try:
        return int(Path("/proc/sys/vm/max_map_count").read_text())
    except (OSError, ValueError):
        return 65530


def release_if_near_map_limit(fraction: float = 0.5) -> bool:
    """Free JAX's in-memory compiled programs when this process holds more than
    ``fraction`` of the kernel's memory-map limit (XLA:CPU maps ~900 regions per
    compiled driver program and unmaps them only when the executable is freed; at the
    limit XLA aborts the process). Returns whether it freed them. Linux only; elsewhere
    a no-op."""
    if _n_maps() <= fraction * _max_maps():
        return False
    import gc

    import jax

    jax.clear_caches()
    gc.collect()
    return True
