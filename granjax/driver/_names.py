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

#: The unit of each output column with one (CSV headers write ``name [unit]``): strains
#: logarithmic and dimensionless, stresses in kPa; the rest are ratios, indices or counts.
UNITS = dict({c: "-" for c in ("eps1", "eps2", "eps3", "epsv", "epsq")},
             **{c: "kPa" for c in ("sig1", "sig2", "sig3", "p", "q", "u_excess")})


def header(name: str) -> str:
    """A CSV header cell: the column's name and, where it has one, its unit."""
    return f"{name} [{UNITS[name]}]" if name in UNITS else name


def column_name(cell: str) -> str:
    """The column's name from a header cell (``"q [kPa]"`` -> ``"q"``)."""
    return cell.split("[", 1)[0].strip()
