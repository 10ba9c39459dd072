"""The paper, regenerated: every claim of Evesque's incremental modelling recomputed
(``claims.json``), with the places where the printed paper slips explained, the
Hvorslev-Roscoe comparison, and the figures (``granjax paper``).
"""

from ._hvorslev import hvorslev_roscoe as hvorslev_roscoe, incremental_plane as incremental_plane

# granjax's own packages use these through this package (not re-exported by granjax)
from ._claims import paper as paper
