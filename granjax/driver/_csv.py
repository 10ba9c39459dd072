"""Trajectories as CSV files: one header line, then one row per valid saved point.

Units: kPa and dimensionless (logarithmic) strain, compression positive (the package's
one convention, :mod:`granjax._conventions`), stated in the header (``q [kPa]``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._names import COLUMNS, INT_COLUMNS, column_name, header
from ._trajectory import Trajectory


def write_csv(trajectory: Trajectory, path, valid_only=True) -> Path:
    """Write the output columns (valid points only) with a header line."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cols = trajectory.columns(valid_only=valid_only)
    n = len(cols["t"])
    with path.open("w") as fh:
        fh.write(",".join(header(c) for c in COLUMNS) + "\n")
        for i in range(n):
            fh.write(",".join(
                str(int(cols[c][i])) if c in INT_COLUMNS else repr(float(cols[c][i])) for c in COLUMNS
            ) + "\n")
    return path


def read_csv(path) -> dict:
    """Read a CSV written by :func:`write_csv` back into numpy columns."""
    path = Path(path)
    with path.open() as fh:
        names = [column_name(c) for c in fh.readline().strip().split(",")]
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, j] for j, name in enumerate(names)}
