"""Lab data readers: the Karlsruhe fine sand (KFS) ``.dat`` format and generic CSV.

Every reader returns :class:`LabTest` objects in granjax's convention:
compression positive, kPa, **logarithmic** strain (engineering strains are converted with
``eps_log = -ln(1 - eps_eng)``, per component and for the volumetric strain), void ratio
``e``. Errors name the file, the line and the column; suspicious data gives a
``DataWarning`` (never silence).

- ``kind = "drained"``: columns ``eps1, epsv, q, p`` (and ``e`` when given); cell pressure
  ``sigma3 = p0`` (isotropic consolidation).
- ``kind = "undrained"``: ``eps1, q, p`` (and ``u``).
- ``kind = "oedometric"``: ``sig1, eps1`` (and ``e``).
"""

from __future__ import annotations

import csv
import math
import os
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._status import ConfigError
from ._kinds import KINDS, OEDOMETER_SEATING_STRESS, TEST_KINDS

NEEDED = {name: k.needed for name, k in TEST_KINDS.items()}

#: Where the Karlsruhe fine sand database is read from when ``GRANJAX_KFS_DIR`` is not
#: set (relative to the working directory: a checkout beside the data's folder).
KFS_DEFAULT = "../shared/data/kfs"


def kfs_dir() -> Path:
    """The KFS data folder: ``$GRANJAX_KFS_DIR``, else :data:`KFS_DEFAULT`."""
    return Path(os.environ.get("GRANJAX_KFS_DIR", KFS_DEFAULT))
STRAINS = ("eps1", "epsv", "eps3", "epsq")
STRESSES = ("q", "p", "sig1", "sig3", "u")
UNITS = {
    "%": ("strain", 0.01), "percent": ("strain", 0.01), "-": ("strain", 1.0), "fraction": ("strain", 1.0),
    "kpa": ("stress", 1.0), "mpa": ("stress", 1000.0), "pa": ("stress", 1e-3),
}


class ExtensionTestError(ConfigError):
    """An undrained extension test (``eps1 < 0``): only compression tests are compared;
    :func:`read_kfs_dir` leaves such files out."""


class DataWarning(UserWarning):
    """Suspicious but usable lab data (e.g. a void ratio outside the physical range)."""


@dataclass(eq=False)
class LabTest:
    """One measured test, in granjax's convention."""

    id: str
    kind: str
    data: dict
    p0: float
    e0: float | None
    source: str = ""
    meta: dict = field(default_factory=dict)
    #: the file line of each data row (for messages), when the reader knows it
    lines: np.ndarray | None = None
    #: the first data row modelled and scored (an oedometer's seating, :func:`seat`)
    first: int = 0

    @property
    def n(self):
        return len(next(iter(self.data.values())))

    @property
    def control(self):
        """The controlling variable the model is compared on."""
        return TEST_KINDS[self.kind].control


def seat(test: LabTest, where: str) -> LabTest:
    """The oedometer rule (the same for fitting, prediction and scores): the modelled and
    scored part of an oedometer record starts where its first loading reaches the seating
    stress :data:`~granjax.calibration._kinds.OEDOMETER_SEATING_STRESS`, from the void
    ratio measured there (interpolated in ``sig1``); the bedding phase below it, and any
    later point below it, is neither simulated nor scored. Sets ``p0`` (the seating stress,
    or the first ``sig1`` above it), ``e0`` and :attr:`LabTest.first`; other kinds pass."""
    if test.kind != "oedometric":
        return test
    s = np.asarray(test.data["sig1"], dtype=float)
    seat_at = OEDOMETER_SEATING_STRESS
    above = np.flatnonzero(s >= seat_at)
    if above.size == 0:
        _fail(where, f"test {test.id!r}: sig1 never reaches the seating stress {seat_at:g} kPa (largest "
              f"{float(s.max()):g} kPa): no part of the record to model")
    k = int(above[0])
    test.first = k
    test.p0 = max(float(s[0]), seat_at)
    if "e" in test.data and k > 0:
        e = np.asarray(test.data["e"], dtype=float)
        w = (seat_at - s[k - 1]) / (s[k] - s[k - 1])
        test.e0 = float(e[k - 1] + w * (e[k] - e[k - 1]))
    elif "e" in test.data:
        test.e0 = float(test.data["e"][0])
    return test


def _fail(where, msg):
    raise ConfigError(f"{where}: {msg}")


def log_strain(eps_eng):
    """Engineering (compression positive) to logarithmic strain: ``-ln(1 - eps)``."""
    eps_eng = np.asarray(eps_eng, dtype=float)
    return -np.log1p(-eps_eng)


#: The void ratios a sand test may have (``e_range`` widens it for unusual soils).
E_RANGE = (0.2, 2.5)
#: The least range of the control variable a test needs to be compared on.
MIN_CONTROL_RANGE = {"eps1": 1e-5, "sig1": 1.0}


def _line(test: LabTest, where, row):
    """``file:line`` of data row ``row`` (0-based), or the data row number."""
    if test.lines is not None and row < len(test.lines):
        return f"{test.source or where}:{int(test.lines[row])}"
    return f"{where} (data row {row + 1})"


def check_e_range(e_range, where="e_range"):
    """``(lo, hi)`` with ``0 < lo < hi``."""
    try:
        lo, hi = (float(x) for x in e_range)
    except (TypeError, ValueError):
        _fail(where, f"{e_range!r}: expected [lo, hi]")
    if not (0.0 < lo < hi):
        _fail(where, f"{[lo, hi]}: expected 0 < lo < hi")
    return lo, hi


def _check_columns(test: LabTest, where, e_range=E_RANGE):
    for name in NEEDED[test.kind]:
        if name not in test.data:
            _fail(where, f"missing column {name!r} for a {test.kind} test (has {', '.join(test.data)})")
    for name, col in test.data.items():
        bad = np.flatnonzero(~np.isfinite(col))
        if bad.size:
            _fail(where, f"column {name!r} has a NaN or infinite value at data row {bad[0] + 1}")
    if test.n < 3:
        _fail(where, f"only {test.n} data rows; need at least 3")
    ctrl = test.data[test.control]
    span = float(np.max(ctrl) - np.min(ctrl))
    if span < MIN_CONTROL_RANGE[test.control]:
        _fail(where, f"test {test.id!r}: the control variable {test.control!r} has no range "
              f"(from {float(np.min(ctrl)):g} to {float(np.max(ctrl)):g}; a {test.kind} test needs at least "
              f"{MIN_CONTROL_RANGE[test.control]:g}): nothing to compare the model on")
    if np.unique(ctrl).size < 3:
        _fail(where, f"test {test.id!r}: only {np.unique(ctrl).size} distinct values of {test.control!r}; "
              "need at least 3")
    if test.kind != "oedometric":
        # Logger noise makes small backward steps; a real reversal (> 1 % of the range) is an error.
        running = np.maximum.accumulate(ctrl)
        back = running - ctrl
        span = max(float(running[-1] - ctrl[0]), 1e-12)
        if np.any(back > 0.01 * span):
            i = int(np.flatnonzero(back > 0.01 * span)[0])
            _fail(where, f"control variable {test.control!r} is not monotonic: it falls back to {ctrl[i]:g} after "
                  f"reaching {running[i]:g} (data row {i + 1}); compression tests need increasing eps1 "
                  f"(extension: flip the sign; cycles: split the file)")
        keep = ctrl >= running
        if not np.all(keep):
            warnings.warn(f"{where}: {int((~keep).sum())} row(s) where {test.control} steps back by less than "
                          f"1 % of its range (logger noise) were dropped", DataWarning, stacklevel=3)
            test.data = {k: v[keep] for k, v in test.data.items()}
            if test.lines is not None:
                test.lines = test.lines[keep]
    lo, hi = e_range
    widen = "; set e_range = [lo, hi] in the [[data]] table for an unusual soil"
    if "e" in test.data:
        out = np.flatnonzero((test.data["e"] <= lo) | (test.data["e"] >= hi))
        if out.size:
            i = int(out[0])
            _fail(_line(test, where, i), f"void ratio e = {test.data['e'][i]:g} is outside the plausible range "
                  f"({lo:g}, {hi:g}) for test {test.id!r}" + widen)
    if test.e0 is not None and not (lo < test.e0 < hi):
        _fail(where, f"initial void ratio e0 = {test.e0:g} of test {test.id!r} is outside the plausible range "
              f"({lo:g}, {hi:g})" + widen)
    if not test.p0 > 0:
        _fail(where, f"initial mean stress p0 = {test.p0:g} kPa must be > 0")


# --- KFS .dat --------------------------------------------------------------------------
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
    _fail(where, f"not a KFS drained/undrained/oedometer file (header {header.strip()!r}, {n_cols} columns)")


def read_meta(path) -> dict:
    """``tests_meta.csv`` of the KFS folder: ``{test_id: {p0_kPa, e0, ...}}``."""
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.DictReader(fh))
    except (UnicodeDecodeError, csv.Error) as exc:
        _fail(str(path), f"not a readable UTF-8 CSV file ({exc})")
    if rows and "test_id" not in rows[0]:
        _fail(str(path), f"no 'test_id' column (header: {', '.join(rows[0])})")
    return {r["test_id"]: r for r in rows}


def read_kfs(path, meta: dict | None = None, e0=None, strain="engineering", e_range=E_RANGE) -> LabTest:
    """Read one KFS ``.dat`` file (two header lines, names then units; tab/space separated).

    ``e0`` comes from the file (drained, oedometric), else from ``meta`` (``tests_meta.csv``,
    needed for the undrained files, which hold no void ratio), else from the argument.
    """
    path = Path(path)
    where = str(path)
    if not path.exists():
        _fail(where, "file not found")
    lines = path.read_text(errors="replace").splitlines()
    if len(lines) < 4:
        _fail(where, f"only {len(lines)} lines; a KFS file has two header lines then numbers")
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
            _fail(f"{where}:{k}", f"non-numeric cell {bad!r}")
        if len(rows[-1]) != len(rows[0]):
            _fail(f"{where}:{k}", f"{len(rows[-1])} values, expected {len(rows[0])} like the first data row")
    if not rows:
        _fail(where, "no data rows")
    arr = np.asarray(rows)
    kind = _kfs_kind(lines[0], arr.shape[1], where)
    names = _KFS_LAYOUT[kind]
    if not units:
        units = list(_KFS_UNITS[kind])
        warnings.warn(f"{where}: no units line; assuming the KFS units {units}", DataWarning, stacklevel=2)
    if len(units) != len(names):
        _fail(where, f"units line {lines[1].strip()!r} has {len(units)} entries, expected {len(names)}")
    data = {}
    for j, name in enumerate(names):
        col = arr[:, j]
        unit = units[j].strip().lower()
        if name == "e" or name == "eta":
            data[name] = col  # the drained header says [%] for the void ratio, the value is e
            continue
        if unit not in UNITS:
            _fail(where, f"unknown unit {units[j]!r} for column {name!r} (known: {', '.join(UNITS)})")
        dim, factor = UNITS[unit]
        col = col * factor
        if name in STRAINS:
            if dim != "strain":
                _fail(where, f"column {name!r} has stress unit {units[j]!r}")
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
        _fail(where, "undrained KFS files hold no void ratio: give a tests_meta.csv (meta=) or e0")
    if kind == "undrained" and np.all(data["eps1"] <= 0):
        raise ExtensionTestError(f"{where}: an extension test (eps1 < 0): only compression tests are compared "
                                 "(flip the sign to use it)")
    _check_columns(test, where, check_e_range(e_range))
    return test


def _is_number(s):
    try:
        float(s)
        return True
    except ValueError:
        return False


def read_kfs_dir(folder, kinds=KINDS, pattern="*.dat", skip_extension=True, e_range=E_RANGE) -> list[LabTest]:
    """All KFS files of a folder tree (``TMD/``, ``TMU/``, ``OE/``), with its ``tests_meta.csv``."""
    folder = Path(folder)
    if not folder.is_dir():
        _fail(str(folder), "KFS data folder not found (set GRANJAX_KFS_DIR)")
    metas = [m for m in (folder / "tests_meta.csv", folder.parent / "tests_meta.csv") if m.exists()]
    meta = read_meta(metas[0]) if metas else {}
    tests = []
    for p in sorted(folder.rglob(pattern), key=lambda q: (q.parent.name, _natural(q.stem))):
        try:
            t = read_kfs(p, meta=meta, e_range=e_range)
        except ExtensionTestError:
            if skip_extension:
                continue
            raise
        if t.kind in kinds:
            tests.append(t)
    return tests


def _natural(s):
    m = re.match(r"(\D*)(\d*)", s)
    return (m.group(1), int(m.group(2) or 0))


# --- generic CSV -------------------------------------------------------------------------
def read_csv_tests(path, kind, columns=None, units=None, sign=1.0, strain="logarithmic", test_id=None,
                   p0=None, e0=None, meta=None, e_range=E_RANGE) -> list[LabTest]:
    """Read one or several tests from a CSV file with a header line.

    ``columns``: granjax name -> CSV header (default: the same names); ``units``: granjax
    name -> ``"%"``, ``"-"``/``"fraction"``, ``"kPa"``, ``"MPa"``, ``"Pa"`` (default: ``-``
    and kPa); ``sign = -1`` for tension-positive files; ``strain``: ``"engineering"`` or
    ``"logarithmic"``; ``test_id``: the header of a column holding several tests. Initial
    state: ``p0``/``e0`` arguments, else ``meta[test]`` (``{"p0": .., "e0": ..}``), else the
    first row (``p``, ``e``). ``e_range``: the plausible void ratios (default
    :data:`E_RANGE`); a value outside is an error naming the line. The file may start with
    a UTF-8 byte-order mark (what spreadsheet programs write).
    """
    path = Path(path)
    where = str(path)
    if kind not in KINDS:
        _fail(where, f"kind = {kind!r}; use one of {', '.join(KINDS)}")
    if strain not in ("engineering", "logarithmic"):
        _fail(where, f"strain = {strain!r}; use 'engineering' or 'logarithmic'")
    if not path.exists():
        _fail(where, "file not found")
    columns = dict(columns or {})
    units = {k: str(v) for k, v in (units or {}).items()}
    e_range = check_e_range(e_range)
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            try:
                header = [h.strip() for h in next(reader)]
            except StopIteration:
                _fail(where, "empty file")
            body = [(k, r) for k, r in enumerate(reader, start=2) if any(c.strip() for c in r)]
    except UnicodeDecodeError as exc:
        _fail(where, f"not UTF-8 text (byte {exc.start}: {exc.reason}); save the file as UTF-8 CSV")
    except csv.Error as exc:
        _fail(where, f"not a readable CSV file ({exc})")
    wanted = {name: columns.get(name, name) for name in
              set(NEEDED[kind]) | {k for k in columns if k != "test_id"} | ({"e"} if "e" in header or "e" in columns else set())}
    for name, col in wanted.items():
        if col not in header:
            if name in NEEDED[kind]:
                _fail(where, f"missing column {col!r} (for {name!r}); header has {', '.join(header)}")
    present = {name: header.index(col) for name, col in wanted.items() if col in header}
    id_col = None
    if test_id is not None:
        if test_id not in header:
            _fail(where, f"missing test-id column {test_id!r}; header has {', '.join(header)}")
        id_col = header.index(test_id)
    groups: dict[str, dict[str, list]] = {}
    lines: dict[str, list[int]] = {}  # the file line of each test's rows
    for k, row in body:
        if len(row) < len(header):
            _fail(f"{where}:{k}", f"{len(row)} cells, the header has {len(header)}")
        tid = row[id_col].strip() if id_col is not None else path.stem
        g = groups.setdefault(tid, {n: [] for n in present})
        lines.setdefault(tid, []).append(k)
        for name, j in present.items():
            cell = row[j].strip()
            try:
                val = float(cell)
            except ValueError:
                _fail(f"{where}:{k}", f"non-numeric cell {cell!r} in column {header[j]!r}")
            if math.isnan(val):
                _fail(f"{where}:{k}", f"NaN in column {header[j]!r}")
            g[name].append(val)
    if not groups:
        _fail(where, "no data rows")
    tests = []
    for tid, g in groups.items():
        data = {}
        line_no = np.asarray(lines[tid])
        for name, vals in g.items():
            col = np.asarray(vals, dtype=float)
            unit = units.get(name, "-" if name in STRAINS else "kPa" if name in STRESSES else None)
            if unit is not None and name != "e":
                if unit.lower() not in UNITS:
                    _fail(where, f"units.{name} = {unit!r}: unknown unit (known: %, -, fraction, kPa, MPa, Pa)")
                dim, factor = UNITS[unit.lower()]
                expected = "strain" if name in STRAINS else "stress"
                if dim != expected:
                    _fail(where, f"units.{name} = {unit!r}: a {dim} unit for a {expected} column")
                col = col * factor
            if name in STRAINS or name in STRESSES or name == "sig1":
                col = sign * col
            if name in STRAINS and strain == "engineering":
                col = log_strain(col)
            data[name] = col
        m = (meta or {}).get(tid, {})
        p_start = p0 if p0 is not None else m.get("p0")
        if p_start is None:
            p_start = data["p"][0] if "p" in data else max(data["sig1"][0], 1.0)
        e_start = e0 if e0 is not None else m.get("e0", data["e"][0] if "e" in data else None)
        test = LabTest(id=tid, kind=kind, data=data, p0=float(p_start),
                       e0=None if e_start is None else float(e_start), source=where, meta=dict(m), lines=line_no)
        test = seat(test, f"{where} ({tid})")
        if test.e0 is None:
            _fail(f"{where} ({tid})", "no initial void ratio: give an 'e' column, meta or e0")
        _check_columns(test, f"{where} ({tid})", e_range)
        tests.append(test)
    return tests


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
