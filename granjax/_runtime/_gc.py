"""Python's cyclic garbage collector, run less often while programs are traced.

Tracing a driver program (diffrax's loops, a fit's Jacobian of them) allocates millions
of small Python objects, nearly all of which live until the trace ends. With Python's
default first-generation threshold (700 allocations), the collector runs every few
hundred of them and, as the traced program grows, each older-generation collection scans
it all again: about a tenth of a cold ``granjax`` demo's time. With a threshold of
:data:`FIRST_GENERATION` the same run collects about a hundredth as often, in a fifth of
the time. The older generations keep their ratios, so garbage made of cycles is still
collected, in larger and rarer batches.

The command line and the test suite apply it through :func:`granjax.configure_runtime`;
the library alone never changes the collector. A threshold the user set (anything but
Python's default) wins.
"""

from __future__ import annotations

import gc

#: the first generation's threshold :func:`prefer_fewer_collections` sets
FIRST_GENERATION = 100_000
#: Python's default first-generation threshold: any other value is the user's choice
PYTHON_DEFAULT = 700


def prefer_fewer_collections(first: int = FIRST_GENERATION) -> bool:
    """Raise the collector's first-generation threshold to ``first`` where it is
    Python's default (and the collector is on); returns whether it did."""
    threshold = gc.get_threshold()
    if not gc.isenabled() or threshold[0] != PYTHON_DEFAULT:
        return False
    gc.set_threshold(int(first), *threshold[1:])
    return True
