"""A persistent XLA compilation cache for the command line and the test suite.

Compiling a driver program takes seconds; running it takes milliseconds. The command
line therefore keeps JAX's compiled executables on disk, in a folder keyed by the
jax and jaxlib versions (a new JAX never reads an old entry):

    $GRANJAX_CACHE_DIR, else $XDG_CACHE_HOME/granjax, else ~/.cache/granjax
        /jax-<jax version>-jaxlib-<jaxlib version>/

``GRANJAX_CACHE_DIR=off`` disables it, and so does ``GRANJAX_COMPILATION_CACHE=0`` for
the compilation cache alone. The library never turns it on by itself (a host program
owns its JAX configuration): the command line calls :func:`enable_compilation_cache`,
and so can a user, through :func:`granjax.configure_runtime`.

**Size.** JAX's own size limit (``jax_compilation_cache_max_size``) scans the whole
folder on every write, under a file lock: a process that compiles N programs pays
O(N^2). granjax therefore sets no JAX limit and trims the folder itself, once, when the
cache is enabled (:func:`trim`): the least recently used entries go until the folder
holds at most ``GRANJAX_CACHE_MAX_BYTES`` (2 GiB by default). A folder can outgrow the
limit within one process's run; the next process trims it.

**Parallel writers.** Without a limit JAX writes an entry with a plain write and reads
it without a lock. A process that reads an entry while another writes it finds it
truncated, which JAX reports as a warning and answers by compiling the program afresh:
never a wrong program. granjax's own exported programs (:mod:`granjax._runtime._export`)
are written atomically.

**What is cached.** Every compilation (no minimum compile time). Programs with host
callbacks are never cached by JAX; granjax's driver inserts none in a forward run
(diffrax runs with ``throw=False``; failures are status codes), and the command line
keeps them out of derivatives too (equinox's checks as NaN,
:mod:`granjax._runtime._checks`).

**Memory maps.** XLA:CPU maps about 900 memory regions per compiled driver program and
unmaps them only when the executable is freed; a process that compiles enough programs
reaches the kernel's ``vm.max_map_count`` and XLA aborts it (seen once while writing a
cache entry, the allocation that failed). :func:`release_if_near_map_limit` frees the
in-memory executables before that: the test suite calls it after every test, and
``granjax paper`` between its parts.
"""

from __future__ import annotations

import os
from pathlib import Path

from .._env import switched_off

#: The folder size :func:`trim` keeps by default (``GRANJAX_CACHE_MAX_BYTES`` overrides).
DEFAULT_MAX_BYTES = 2 * 1024**3


def cache_dir(root: str | os.PathLike | None = None) -> Path | None:
    """The cache folder of this JAX under ``root``.

    Args:
        root: the cache's root folder; default: the environment's (module docstring).

    Returns:
        The folder, or ``None`` when the cache is disabled.
    """
    import jax
    import jaxlib

    root = os.environ.get("GRANJAX_CACHE_DIR") if root is None else str(root)
    if root is not None and root.strip().lower() in ("off", "0", "none", "false", ""):
        return None
    if root is None:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        root = str(Path(base) / "granjax")
    return Path(root) / f"jax-{jax.__version__}-jaxlib-{jaxlib.__version__}"


def _max_bytes() -> int:
    try:
        return int(os.environ.get("GRANJAX_CACHE_MAX_BYTES", DEFAULT_MAX_BYTES))
    except ValueError:
        return DEFAULT_MAX_BYTES


def enable_compilation_cache(root: str | os.PathLike | None = None) -> Path | None:
    """Turn on JAX's persistent compilation cache in :func:`cache_dir` of ``root``.

    Args:
        root: as for :func:`cache_dir`.

    Returns:
        The folder; ``None`` when disabled (``GRANJAX_COMPILATION_CACHE=0``) or when the
        folder cannot be created (then everything still works, compiled afresh).
    """
    import jax

    folder = cache_dir(root)
    if folder is None or switched_off(os.environ.get("GRANJAX_COMPILATION_CACHE")):
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    trim(folder, _max_bytes())
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    jax.config.update("jax_compilation_cache_max_size", -1)  # no scan per write: trim() keeps the size
    return folder


def _entries(folder: Path):
    """``(last use, size, path)`` of every entry: JAX's executables and granjax's exports."""
    out = []
    for path in list(folder.glob("*-cache")) + list(folder.glob("export-*.bin")):
        try:
            st = path.stat()
        except OSError:  # removed by another process meanwhile
            continue
        out.append((max(st.st_atime, st.st_mtime), st.st_size, path))
    return out


def trim(folder, max_bytes: int) -> int:
    """Remove the least recently used entries of ``folder`` until it holds at most
    ``max_bytes``.

    Args:
        folder: a cache folder (:func:`cache_dir`).
        max_bytes: the size to keep; ``<= 0`` keeps everything.

    Returns:
        How many entries were removed.
    """
    if max_bytes <= 0:
        return 0
    entries = sorted(_entries(Path(folder)))
    total = sum(size for _, size, _ in entries)
    removed = 0
    for _, size, path in entries:
        if total <= max_bytes:
            break
        try:
            path.unlink()
        except OSError:
            continue
        if path.name.endswith("-cache"):  # the access-time file a size-limited JAX cache kept
            path.with_name(path.name[: -len("-cache")] + "-atime").unlink(missing_ok=True)
        total -= size
        removed += 1
    return removed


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
    ``fraction`` of the kernel's memory-map limit (module docstring). Linux only;
    elsewhere a no-op.

    Returns:
        Whether it freed them.
    """
    if _n_maps() <= fraction * _max_maps():
        return False
    import gc

    import jax

    jax.clear_caches()
    gc.collect()
    return True
