"""The command line's runtime: the settings of a whole process that make granjax's
programs cheap to get, which the library itself never applies to the process.

* three XLA:CPU choices (:mod:`granjax._xla`): a single path's loops compiled as one
  function each (about twice as fast), the classic emitters (about a third
  less compile time) and XLA's own loops for reductions (batches about a quarter faster).
  Where they are not in ``XLA_FLAGS``, granjax's own calls made outside any trace carry
  the last two per program instead (:func:`granjax.compiler_options`; the first has no
  per-program form);
* JAX's persistent compilation cache (:mod:`._cache`): a program compiled once is read
  back by every later process;
* exported programs (:mod:`._export`): a program traced once is read back too;
* equinox's run-time checks as NaN instead of host callbacks (:mod:`._checks`): the
  derivatives of driver runs can then be cached and exported;
* Python's garbage collector run less often (:mod:`._gc`): about a tenth of a cold
  command's time went to collections while its programs were traced.

The command line (``granjax ...``) and the test suite call :func:`configure_runtime`;
a library user opts in with the same call.
"""

from __future__ import annotations

from ._cache import enable_compilation_cache
from ._checks import prefer_nan_checks
from ._export import enable_exports
from ._gc import prefer_fewer_collections
from .._xla import prefer_measured_cpu_flags


def configure_runtime(compilation_cache=True, exports=True, xla_flags=True, nan_checks=True,
                      fewer_collections=True) -> dict:
    """Apply the command line's process-wide settings to this process.

    Call it first, before any JAX computation: XLA reads its flags when JAX starts its
    CPU backend, and equinox reads its error mode when a check is traced. A setting the
    user already chose in the environment (``XLA_FLAGS`` naming the flag,
    ``EQX_ON_ERROR``, ``GRANJAX_CACHE_DIR=off``, ``GRANJAX_COMPILATION_CACHE=0``,
    ``GRANJAX_XLA_DEFAULTS=0``, a garbage-collector threshold of their own) wins.

    Args:
        compilation_cache: keep compiled programs on disk (``~/.cache/granjax`` or
            ``GRANJAX_CACHE_DIR``).
        exports: keep the exported (traced) programs of simulations and fits there too.
        xla_flags: XLA:CPU's classic kernel emitters, XLA's own reductions and a
            single path's loops as one function each (on the jaxlib versions
            measured: :data:`granjax._xla.FLAGS`).
        nan_checks: equinox's run-time checks return NaN instead of raising through a
            host callback, so that derivatives can be cached and exported.
        fewer_collections: Python's cyclic garbage collector runs after
            :data:`granjax._runtime._gc.FIRST_GENERATION` allocations instead of 700
            (tracing a program allocates millions of objects that live until it ends).

    Returns:
        What was applied: ``{"compilation_cache": folder or None, "exports": folder or
        None, "xla_flags": bool, "nan_checks": bool, "fewer_collections": bool}``.
    """
    applied = {"xla_flags": prefer_measured_cpu_flags() if xla_flags else False,
               "nan_checks": prefer_nan_checks() if nan_checks else False,
               "fewer_collections": prefer_fewer_collections() if fewer_collections else False}
    applied["compilation_cache"] = enable_compilation_cache() if compilation_cache else None
    applied["exports"] = enable_exports() if exports and applied["compilation_cache"] is not None else None
    return applied

# granjax's own packages use these through this package (not re-exported by granjax)
from ._background import Background as Background
from ._cache import release_if_near_map_limit as release_if_near_map_limit
from ._export import (
    call_exported as call_exported,
    prepare_exported as prepare_exported,
    simulate_exported as simulate_exported,
    trajectory_structure as trajectory_structure,
    trajectory_unflatten as trajectory_unflatten,
)
