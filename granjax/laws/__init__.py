"""Laws: the zone interface, parameter tables, nu-laws, stiffness laws, Evesque's
incremental laws, Cam-clay, and the registry that builds a law from its name.

Everything here is below the driver: a law maps a state and an increment direction to
zones (linear incremental relations with their admissibility), and knows nothing of
loading programs.
"""

from ._base import AbstractLaw as AbstractLaw, Zones as Zones
from ._camclay import (
    CamClay as CamClay,
    modified_cam_clay as modified_cam_clay,
    camclay_oedometric_eta as camclay_oedometric_eta,
    camclay_oedometric_eta_limit as camclay_oedometric_eta_limit,
    original_cam_clay as original_cam_clay,
)
from ._evesque import (
    EvesqueAnisotropic as EvesqueAnisotropic,
    EvesqueInducedAnisotropy as EvesqueInducedAnisotropy,
    EvesqueCompression as EvesqueCompression,
    EvesqueIsotropic as EvesqueIsotropic,
    anisotropic_N as anisotropic_N,
    isotropic_N as isotropic_N,
    oedometric_K0_rowe as oedometric_K0_rowe,
    undrained_slope_anisotropic as undrained_slope_anisotropic,
)
from ._hypoplastic import (
    Hypoplastic as Hypoplastic,
    HypoplasticIGS as HypoplasticIGS,
    limit_void_ratios as limit_void_ratios,
)
from ._nu import (
    AbstractNuLaw as AbstractNuLaw,
    BrokenRowe as BrokenRowe,
    CallableNu as CallableNu,
    Dissipation as Dissipation,
    PowerNu as PowerNu,
    Rowe as Rowe,
    StateRowe as StateRowe,
    dilatancy_at_origin as dilatancy_at_origin,
    rowe_by_dissipation as rowe_by_dissipation,
    rowe_dissipation as rowe_dissipation,
    schofield_wroth as schofield_wroth,
    schofield_wroth_dissipation as schofield_wroth_dissipation,
)
from ._parameters import Parameter as Parameter
from ._rate import AbstractRateLaw as AbstractRateLaw
from ._rate_solve import NormRate as NormRate, PiecewiseRate as PiecewiseRate
from ._registry import make_law as make_law, register_law as register_law
from ._stiffness import (
    AbstractStiffness as AbstractStiffness,
    CallableStiffness as CallableStiffness,
    DensityStiffness as DensityStiffness,
    HyperbolicStiffness as HyperbolicStiffness,
    PowerStiffness as PowerStiffness,
    state_parameter as state_parameter,
)

# granjax's own packages use these through this package (not re-exported by granjax)
from ._base import check_law as check_law
from ._hypoplastic import EC0 as EC0, HS as HS, N_B as N_B, PHI_C as PHI_C
from ._parameters import (
    CAMCLAY_M as CAMCLAY_M,
    CSL_GAMMA as CSL_GAMMA,
    CSL_LAM as CSL_LAM,
    E_REF as E_REF,
    K_C as K_C,
    K_E as K_E,
    K_P as K_P,
    LAM_C as LAM_C,
    M_D as M_D,
    N_C as N_C,
    N_EXP as N_EXP,
    ROWE_M as ROWE_M,
    describe as describe,
    same_meaning as same_meaning,
)
from ._registry import resolve_reference as resolve_reference
from ._rate_solve import newton as newton, newton_rate_response as newton_rate_response
from ._response import (
    Reduction as Reduction,
    reduce_rows as reduce_rows,
    solve3 as solve3,
    zone_scale as zone_scale,
)
from ._stiffness import critical_specific_volume as critical_specific_volume
