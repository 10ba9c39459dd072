"""Sensitivity studies: designs (grid, Latin hypercube, Sobol, Saltelli), quantities of
interest, the vmapped multi-device evaluation with its chunk store, Sobol indices, local
sensitivities and the ``granjax sweep`` job.
"""

from ._designs import (
    Design as Design,
    Variable as Variable,
    grid as grid,
    latin_hypercube as latin_hypercube,
    make_design as make_design,
    saltelli as saltelli,
    sobol as sobol,
)
from ._job import load_sweep as load_sweep, run_sweep as run_sweep
from ._quantities import QUANTITIES as QUANTITIES, Quantity as Quantity, Run as Run, parse_quantity as parse_quantity
from ._sobol import sobol_indices as sobol_indices
from ._model import Sweep as Sweep, make_sweep as make_sweep
from ._store import ChunkStore as ChunkStore
from ._sweep import (
    SweepResult as SweepResult,
    evaluate_sweep as evaluate_sweep,
    local_sensitivities as local_sensitivities,
)

# granjax's own packages use these through this package (not re-exported by granjax)
from ._job import summary as summary
