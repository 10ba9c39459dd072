"""The mixed-control driver: loading programs (stages of three control rows and a stop
condition), the mixed algebra that solves a law's zones under those rows, the phase
that integrates one set of rows with diffrax, :func:`simulate` over a whole program,
its :class:`Trajectory`, the driver's :class:`Options`, and the TOML program reader.
"""

from .._state import MaterialState as MaterialState, initial_state as initial_state
from ._csv import read_csv as read_csv, write_csv as write_csv
from ._options import Options as Options
from ._program_toml import Config as Config, load_program as load_program, parse_program as parse_program
from ._simulate import increments as increments, response as response, simulate as simulate
from ._stage import (
    Condition as Condition,
    Program as Program,
    Stage as Stage,
    constant_p as constant_p,
    drained_extension as drained_extension,
    drained_triaxial as drained_triaxial,
    isotropic as isotropic,
    oedometric as oedometric,
    parse_condition as parse_condition,
    program as program,
    proportional as proportional,
    rows as rows,
    true_triaxial as true_triaxial,
    undrained as undrained,
)
from ._trajectory import COLUMNS as COLUMNS, Trajectory as Trajectory, check as check

# granjax's own packages use these through this package (not re-exported by granjax)
from ._names import header as header
from ._options import FIRST_PASS_STEPS as FIRST_PASS_STEPS, with_max_steps as with_max_steps
from ._program_toml import parse_law as parse_law, read_toml as read_toml, toml_number as toml_number
from ._simulate import integrate as integrate, prepare as prepare
