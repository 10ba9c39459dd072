"""granjax: a differentiable material-point driver for granular media (JAX + diffrax).

Conventions (one, everywhere): compression positive, principal components
``(s1, s2, s3)`` with axis 1 axial, kPa and logarithmic strain; see
:mod:`granjax._conventions`.
"""

import jax as _jax

from ._xla import prefer_classic_cpu_emitters as _prefer_classic_cpu_emitters

_jax.config.update("jax_enable_x64", True)
_prefer_classic_cpu_emitters()  # XLA:CPU compiles the driver's programs faster (granjax/_xla.py)

from . import _config as _config  # noqa: E402,F401
from . import _errors as results  # noqa: E402
from . import _io as _io  # noqa: E402,F401
from ._conventions import (  # noqa: E402
    M_rowe_from_triaxial as M_rowe_from_triaxial,
    M_triaxial as M_triaxial,
    deviator as deviator,
    deviatoric_strain as deviatoric_strain,
    mean_stress as mean_stress,
    phi_from_rowe_M as phi_from_rowe_M,
    rowe_M_from_phi as rowe_M_from_phi,
    volumetric_strain as volumetric_strain,
)
from ._driver import (  # noqa: E402
    COLUMNS as COLUMNS,
    MaterialState as MaterialState,
    Options as Options,
    Trajectory as Trajectory,
    check as check,
    increments as increments,
    initial_state as initial_state,
    response as response,
    simulate as simulate,
)
from ._config import Config as Config, load_program as load_program, parse_program as parse_program  # noqa: E402
from ._errors import ConfigError as ConfigError, SimulationError as SimulationError, Status as Status  # noqa: E402
from ._hvorslev import hvorslev_roscoe as hvorslev_roscoe, incremental_plane as incremental_plane  # noqa: E402
from ._io import read_csv as read_csv, write_csv as write_csv  # noqa: E402
from ._plot import plot_trajectory as plot_trajectory  # noqa: E402
from ._evesque import (  # noqa: E402
    EvesqueAnisotropic as EvesqueAnisotropic,
    EvesqueInducedAnisotropy as EvesqueInducedAnisotropy,
    EvesqueIsotropic as EvesqueIsotropic,
    anisotropic_N as anisotropic_N,
    isotropic_N as isotropic_N,
    oedometric_K0_rowe as oedometric_K0_rowe,
    undrained_slope_anisotropic as undrained_slope_anisotropic,
)
from ._camclay import (  # noqa: E402
    CamClay as CamClay,
    ModifiedCamClay as ModifiedCamClay,
    OriginalCamClay as OriginalCamClay,
    oedometric_eta as camclay_oedometric_eta,
    oedometric_eta_limit as camclay_oedometric_eta_limit,
)
from ._calibrate import (  # noqa: E402
    FitResult as FitResult,
    fit as fit,
    prediction as prediction,
    prepare as prepare_tests,
    residuals as residuals,
    scores as scores,
    simulate_test as simulate_test,
)
from ._data import (  # noqa: E402
    DataWarning as DataWarning,
    LabTest as LabTest,
    load_kfs as load_kfs,
    read_csv_tests as read_csv_tests,
    read_kfs as read_kfs,
    read_kfs_dir as read_kfs_dir,
)
from ._report import write_report as write_report  # noqa: E402
from ._designs import (  # noqa: E402
    Design as Design,
    Variable as Variable,
    grid as grid,
    latin_hypercube as latin_hypercube,
    make_design as make_design,
    saltelli as saltelli,
    sobol as sobol,
)
from ._qoi import QUANTITIES as QUANTITIES, Quantity as Quantity, Run as Run, parse_quantity as parse_quantity  # noqa: E402
from ._sensitivity import sobol_indices as sobol_indices  # noqa: E402
from ._sweep import (  # noqa: E402
    ChunkStore as ChunkStore,
    Sweep as Sweep,
    SweepResult as SweepResult,
    local_sensitivities as local_sensitivities,
    make_sweep as make_sweep,
)
from ._sweep import evaluate as evaluate_sweep  # noqa: E402
from ._sweep_job import load_sweep as load_sweep, run_sweep as run_sweep  # noqa: E402
from ._law import AbstractLaw as AbstractLaw, Zones as Zones  # noqa: E402
from ._nu import (  # noqa: E402
    AbstractNuLaw as AbstractNuLaw,
    CallableNu as CallableNu,
    Dissipation as Dissipation,
    PowerNu as PowerNu,
    BrokenRowe as BrokenRowe,
    StateRowe as StateRowe,
    Rowe as Rowe,
    RoweDissipation as RoweDissipation,
    SchofieldWroth as SchofieldWroth,
    dilatancy_at_origin as dilatancy_at_origin,
    rowe_dissipation as rowe_dissipation,
    schofield_wroth_dissipation as schofield_wroth_dissipation,
)
from ._stage import (  # noqa: E402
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
from ._stiffness import (  # noqa: E402
    AbstractStiffness as AbstractStiffness,
    CallableStiffness as CallableStiffness,
    DensityStiffness as DensityStiffness,
    HyperbolicStiffness as HyperbolicStiffness,
    PowerStiffness as PowerStiffness,
    state_parameter as state_parameter,
)

def _version():
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("granjax")
    except PackageNotFoundError:  # a source tree on sys.path, not installed
        return "0+unknown"


__version__ = _version()
