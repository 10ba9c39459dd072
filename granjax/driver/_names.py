"""The names of what the driver computes, each list defined once.

Units and signs follow the package's convention (:mod:`granjax._conventions`): kPa,
logarithmic strain, compression positive.
"""

#: Quantities of a state, by name: what a stop condition (``until = "q >= 300"``) may
#: name, in the order of the vector the compiled stop test reads. ``r = s1/s3``;
#: ``u_excess`` is the excess pore pressure of an undrained run of stages.
STATE_QUANTITIES = (
    "t", "eps1", "eps2", "eps3", "sig1", "sig2", "sig3", "p", "q", "eta", "r",
    "epsv", "epsq", "v", "e", "u_excess",
)

#: The output columns of a trajectory, in the order ``granjax simulate`` writes them.
COLUMNS = (
    "stage", "t", "eps1", "eps2", "eps3", "sig1", "sig2", "sig3", "p", "q", "eta",
    "epsv", "epsq", "v", "e", "zone", "branch", "u_excess", "n_admissible",
)

#: The output columns that hold integers (indices and counts).
INT_COLUMNS = frozenset({"stage", "zone", "branch", "n_admissible"})
