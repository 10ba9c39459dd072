"""The Karlsruhe fine sand (KFS) ``.dat`` format of Wichtmann & Triantafyllidis (2016):
two header lines (names, then units), tab or space separated, one test a file, a folder
per kind (``TMD/``, ``TMU/``, ``OE/``) and ``tests_meta.csv`` beside them."""

from __future__ import annotations

import csv
import os
import re
import warnings
from pathlib import Path

import numpy as np

from ._kinds import KINDS
from ._labtest import E_RANGE, STRAINS, DataWarning, LabTest, check_test, fail, check_e_range, log_strain, seat, unit_of

#: Where the Karlsruhe fine sand database is read from when ``GRANJAX_KFS_DIR`` is not
#: set (relative to the working directory: a checkout beside the data's folder).
KFS_DEFAULT = "../shared/data/kfs"


def kfs_dir() -> Path:
    """The KFS data folder: ``$GRANJAX_KFS_DIR``, else :data:`KFS_DEFAULT`."""
    return Path(os.environ.get("GRANJAX_KFS_DIR", KFS_DEFAULT))


_KFS_LAYOUT = {
    "drained": ("eps1", "epsv", "eps3", "epsq", "e", "q", "p", "eta"),
    "undrained": ("eps1", "u", "sig3_total", "sig3", "sig1_total", "sig1", "p", "q"),
    "oedometric": ("sig1", "eps1", "e"),
}


_KFS_UNITS = {
    "drained": ("%", "%", "%", "%", "-", "kPa", "kPa", "-"),
    "undrained": ("%", "kPa", "kPa", "kPa", "kPa", "kPa", "kPa", "kPa"),
    "oedometric": ("kPa", "%", "-"),
}


def _kfs_kind(header: str, n_cols: int, where):
    h = header.lower()
    if "epsv" in h and n_cols == 8:
        return "drained"
    if "sigma3'" in h and n_cols == 8:
        return "undrained"
    if "sigma1" in h and "void" in h and n_cols == 3:
        return "oedometric"
    fail(where, f"not a KFS drained/undrained/oedometer file (header {header.strip()!r}, {n_cols} columns)")


def read_meta(path) -> dict:
    """``tests_meta.csv`` of the KFS folder: ``{test_id: {p0_kPa, e0, ...}}``."""
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.DictReader(fh))
    except (UnicodeDecodeError, csv.Error) as exc:
        fail(str(path), f"not a readable UTF-8 CSV file ({exc})")
    if rows and "test_id" not in rows[0]:
        fail(str(path), f"no 'test_id' column (header: {', '.join(rows[0])})")
    return {r["test_id"]: r for r in rows}


def read_kfs(path, meta: dict | None = None, e0=None, strain="engineering", e_range=E_RANGE) -> LabTest:
    """Read one KFS ``.dat`` file (two header lines, names then units; tab/space separated).

    ``e0`` comes from the file (drained, oedometric), else from ``meta`` (``tests_meta.csv``,
    needed for the undrained files, which hold no void ratio), else from the argument.
    """
    path = Path(path)
    where = str(path)
    if not path.exists():
        fail(where, "file not found")
    lines = path.read_text(errors="replace").splitlines()
    if len(lines) < 4:
        fail(where, f"only {len(lines)} lines; a KFS file has two header lines then numbers")
    units = re.findall(r"\[([^\]]*)\]", lines[1])
    first = 2 if units else 1
    rows, line_no = [], []
    for k, line in enumerate(lines[first:], start=first + 1):
        if not line.strip():
            continue
        line_no.append(k)
        cells = line.split()
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            bad = next(c for c in cells if not _is_number(c))
            fail(f"{where}:{k}", f"non-numeric cell {bad!r}")
        if len(rows[-1]) != len(rows[0]):
            fail(f"{where}:{k}", f"{len(rows[-1])} values, expected {len(rows[0])} like the first data row")
    if not rows:
        fail(where, "no data rows")
    arr = np.asarray(rows)
    kind = _kfs_kind(lines[0], arr.shape[1], where)
    names = _KFS_LAYOUT[kind]
    if not units:
        units = list(_KFS_UNITS[kind])
        warnings.warn(f"{where}: no units line; assuming the KFS units {units}", DataWarning, stacklevel=2)
    if len(units) != len(names):
        fail(where, f"units line {lines[1].strip()!r} has {len(units)} entries, expected {len(names)}")
    data = {}
    for j, name in enumerate(names):
        col = arr[:, j]
        if name == "e" or name == "eta":
            data[name] = col  # the drained header says [%] for the void ratio, the value is e
            continue
        dim, factor = unit_of(units[j], f"{where}: column {name!r}")
        col = col * factor
        if dim != ("strain" if name in STRAINS else "stress"):
            fail(where, f"column {name!r} has a {dim} unit {units[j]!r}")
        if name in STRAINS:
            col = log_strain(col) if strain == "engineering" else col
        data[name] = col
    test_id = path.stem
    m = (meta or {}).get(test_id, {})
    if "e" in data:
        e_start = float(data["e"][0])
    elif m.get("e0"):
        e_start = float(m["e0"])
    else:
        e_start = e0
    p0 = float(data["sig1"][0] if kind == "oedometric" else data["p"][0])
    test = seat(LabTest(id=test_id, kind=kind, data=data, p0=p0, e0=e_start, source=where, meta=dict(m),
                        lines=np.asarray(line_no)), where)
    if kind == "undrained" and e_start is None:
        fail(where, "undrained KFS files hold no void ratio: give a tests_meta.csv (meta=) or e0")
    check_test(test, where, check_e_range(e_range))
    return test


def _is_number(s):
    try:
        float(s)
        return True
    except ValueError:
        return False


def read_kfs_dir(folder, kinds=KINDS, pattern="*.dat", e_range=E_RANGE, only=None) -> list[LabTest]:
    """All KFS files of a folder tree (``TMD/``, ``TMU/``, ``OE/``), with its
    ``tests_meta.csv``; ``only``: the test ids (file stems) to read, chosen before any
    file is read and checked (a refused file outside them stops nothing)."""
    folder = Path(folder)
    if not folder.is_dir():
        fail(str(folder), "KFS data folder not found (set GRANJAX_KFS_DIR)")
    metas = [m for m in (folder / "tests_meta.csv", folder.parent / "tests_meta.csv") if m.exists()]
    meta = read_meta(metas[0]) if metas else {}
    files = sorted(folder.rglob(pattern), key=lambda q: (q.parent.name, _natural(q.stem)))
    if only is not None:
        missing = set(only) - {p.stem for p in files}
        if missing:
            fail(str(folder), f"tests {', '.join(sorted(missing))} not found (has {', '.join(p.stem for p in files)})")
        files = [p for p in files if p.stem in set(only)]
    tests = [read_kfs(p, meta=meta, e_range=e_range) for p in files]
    return [t for t in tests if t.kind in kinds]


def _natural(s):
    m = re.match(r"(\D*)(\d*)", s)
    return (m.group(1), int(m.group(2) or 0))


def load_kfs(*folders, quiet=True):
    """The KFS tests of the sub-folders ``folders`` (``"TMD"``, ``"TMU"``, ``"OE"``) of
    ``$GRANJAX_KFS_DIR`` (default ``../shared/data/kfs``), one list per folder;
    ``quiet`` silences the readers' :class:`DataWarning` (logger noise)."""
    root = kfs_dir()
    with warnings.catch_warnings():
        if quiet:
            warnings.simplefilter("ignore", DataWarning)
        out = [read_kfs_dir(root / f) for f in folders]
    return out[0] if len(out) == 1 else out
