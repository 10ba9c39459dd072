"""Lab tests from CSV files with a header line: one test a file, or several with a
test-id column.

A header names its quantity and, where it states one, its unit: ``Axial strain (%)``,
``q [kPa]``, ``p' (MPa)``. Each granjax quantity is looked for under its own name and the
names lab files give it (:data:`HEADER_NAMES`, compared without case, spaces,
underscores, hyphens and dots); ``columns`` maps any other header. Units come from
``units``, else from the header, else the defaults (strains as fractions, stresses in
kPa). Files of total stresses are read with their pore or back pressure
(:func:`effective_stresses`). How each column was read is kept in
:attr:`~granjax.calibration._labtest.LabTest.reading` (``granjax inspect`` prints it).
How the file is laid out (its delimiter, decimal mark, header line and the lines above
it) is read first, by :mod:`._csv_layout`.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from ._csv_layout import name_key, number, read_rows, select_stage, split_header, stated_void_ratio
from ._kinds import KINDS
from ._labtest import (E_RANGE, NEEDED, STRAINS, DataWarning, LabTest, check_e_range, check_test, fail, log_strain,
                       seat, unit_of)
from ._specimen import (RAW_STRAINS, carried_to_stage, corrected_area, measured_strains, needs_specimen,
                        oedometer_void_ratio, specimen_of)

#: The names lab files give each quantity granjax reads (effective stresses primed or
#: called so; an unprimed sigma is a total stress).
HEADER_NAMES = {
    "eps1": ("eps1", "ε1", "epsilon1", "eps_a", "εa", "axial strain", "vertical strain", "axial strain eps1"),
    "epsv": ("epsv", "εv", "eps_vol", "epsilonv", "volumetric strain", "volume strain", "vol strain"),
    "eps3": ("eps3", "ε3", "epsilon3", "radial strain", "lateral strain"),
    "q": ("q", "q'", "deviator stress", "deviatoric stress", "deviator", "deviator stress q"),
    "p": ("p", "p'", "mean effective stress", "effective mean stress", "mean effective stress p'"),
    "sig1": ("sig1", "sigma1'", "σ1'", "σ'1", "sigma'1", "s1'", "effective axial stress", "axial effective stress",
             "effective vertical stress", "vertical effective stress", "eff axial stress"),
    "sig3": ("sig3", "sigma3'", "σ3'", "σ'3", "sigma'3", "s3'", "effective radial stress", "radial effective stress",
             "effective cell pressure", "effective confining pressure", "effective confining stress",
             "eff radial stress"),
    "e": ("e", "void ratio"),
    # totals and pressures, read into effective stresses (effective_stresses)
    "cell": ("cell", "cell pressure", "sigma3", "σ3", "confining pressure", "total cell pressure",
             "total radial stress", "chamber pressure", "radial pressure"),
    "sig1_total": ("sig1_total", "sigma1", "σ1", "total axial stress", "total vertical stress", "axial stress",
                   "vertical stress", "σv", "sigma v"),
    "u": ("u", "pore pressure", "pore water pressure", "pwp"),
    "du": ("du", "Δu", "delta u", "excess pore pressure", "excess pore water pressure", "excess pwp"),
    "back": ("back", "back pressure", "backpressure"),
    "load": ("load", "axial load", "deviator load", "axial force", "deviator force"),
    "area": ("area", "sample area", "specimen area", "cross section area", "corrected area"),
    # raw measurements, read over the specimen's dimensions (._specimen)
    "disp": ("disp", "axial displacement", "vertical displacement", "axial deformation", "vertical deformation",
             "displacement", "settlement", "ram displacement", "height change", "change in height", "Δh", "delta h"),
    "dvol": ("dvol", "volume change", "sample volume change", "specimen volume change", "change in volume", "ΔV",
             "delta v"),
}
#: the dimension of each quantity (its unit must have it)
DIMENSION = dict({n: "strain" for n in STRAINS}, e=None, load="force", area="area", disp="length", dvol="volume",
                 **{n: "stress" for n in ("q", "p", "sig1", "sig3", "cell", "sig1_total", "u", "du", "back")})
#: the unit of each dimension where neither ``units`` nor the header states one
DEFAULT_UNIT = {"strain": "-", "stress": "kPa", "force": "kN"}
#: quantities whose sign flips with ``sign = -1`` (a tension-positive file)
SIGNED = frozenset(STRAINS) | {"q", "p", "sig1", "sig3", "cell", "sig1_total", "load", "disp", "dvol"}

_BY_KEY = {name_key(alias): name for name, aliases in HEADER_NAMES.items() for alias in aliases}


def map_columns(header, columns, where):
    """``{granjax name: column index}``: the ``columns`` given (a header, with or without
    its unit), then every other header whose name is one of :data:`HEADER_NAMES`. Two
    headers for one quantity are refused (choose with ``columns``)."""
    bare = [split_header(h)[0] for h in header]
    out = {}
    for name, col in columns.items():
        if name not in HEADER_NAMES:
            fail(where, f"columns.{name}: not a quantity granjax reads (use one of {', '.join(HEADER_NAMES)})")
        if col in header:
            out[name] = header.index(col)
        elif col in bare:
            out[name] = bare.index(col)
        else:
            fail(where, f"missing column {col!r} (for {name!r}); header has {', '.join(header)}")
    taken = set(out.values())
    found: dict[str, list[int]] = {}
    for j, b in enumerate(bare):
        name = _BY_KEY.get(name_key(b))
        if name is not None and name not in out and j not in taken:
            found.setdefault(name, []).append(j)
    for name, js in found.items():
        if len(js) > 1:
            fail(where, f"columns {', '.join(repr(header[j]) for j in js)} all read as {name!r}: choose one with "
                 f"columns.{name} = \"...\" (or --columns {name}=...)")
        out[name] = js[0]
    for raw, strain in RAW_STRAINS.items():  # a file's own strain wins over its raw measurement
        if strain in out and raw in out and raw not in columns:
            del out[raw]
    return out


def column_units(header, present, units, where):
    """``{name: {"unit", "from"}}``: the unit of each read column, from ``units``, else the
    header, else :data:`DEFAULT_UNIT`, checked against the quantity's dimension."""
    out = {}
    for name, j in present.items():
        dim = DIMENSION[name]
        if dim is None:  # the void ratio
            continue
        stated = split_header(header[j])[1]
        if name in units:
            unit, origin = units[name], "given"
        elif stated is not None:
            unit, origin = stated, "header"
        elif dim not in DEFAULT_UNIT:  # an area, a length, a volume: no unit a lab writes by default
            example = {"area": "cm2", "length": "mm", "volume": "cm3"}[dim]
            fail(where, f"column {header[j]!r} ({dim}) states no unit: give it (units.{name} = \"{example}\", say)")
        else:
            unit, origin = DEFAULT_UNIT[dim], "default"
        got, _ = unit_of(unit, f"{where}: units.{name}" if origin == "given" else f"{where}: column {header[j]!r}")
        if got != dim:
            label = f"units.{name} = {unit!r}" if origin == "given" else f"column {header[j]!r}: unit {unit!r}"
            fail(where, f"{label}: a {got} unit for a {dim} column")
        out[name] = {"unit": unit, "from": origin}
    return out


def effective_stresses(data, kind, where):
    """Fill in the effective stresses granjax reads from what a file holds.

    The pore pressure is ``u``, else ``back + du`` (back pressure and excess pore
    pressure), else ``back``. Effective ``sig3 = cell - u`` and ``sig1 = sig1_total - u``;
    ``q = load / area``, else ``sig1 - sig3``; ``sig1 = sig3 + q``; ``p = (sig1 + 2 sig3)/3``.
    Where a file gives a quantity itself, it is kept. Total stresses without a pore or back
    pressure are refused (except an oedometer's: it drains to the atmosphere).

    A file that holds every quantity its kind needs is read as it is.

    Returns:
        ``{name: formula}`` of what was computed.
    """
    derived = {}
    if set(NEEDED[kind]) <= set(data):
        return derived
    pore = None
    if "u" in data:
        pore, pore_text = data["u"], "u"
    elif "back" in data and "du" in data:
        pore, pore_text = data["back"] + data["du"], "(back + du)"
    elif "back" in data:
        pore, pore_text = data["back"], "back"
    elif "du" in data and ({"cell", "sig1_total"} & set(data)):
        fail(where, "an excess pore pressure (du) without the back pressure: the effective stresses need both "
             "(a 'back' column, or the absolute pore pressure 'u')")
    totals = [n for n in ("cell", "sig1_total") if n in data and ({"cell": "sig3", "sig1_total": "sig1"}[n] not in data)]
    if totals and pore is None:
        if kind == "oedometric":
            pore, pore_text = np.zeros_like(data[totals[0]]), "0 (an oedometer drains to the atmosphere)"
        else:
            fail(where, f"total stresses ({', '.join(totals)}) but no pore pressure: give the pore pressure (u), the "
                 "back pressure (back, and du for an undrained test), or map the columns as effective stresses "
                 "(columns.sig3 = ..., columns.sig1 = ...)")
    for total, eff in (("cell", "sig3"), ("sig1_total", "sig1")):
        if total in data and eff not in data:
            data[eff] = data[total] - pore
            derived[eff] = f"{total} - {pore_text}"
    if {"load", "area"} <= set(data):  # a triaxial cell's deviator load; an oedometer's axial load
        name = "sig1" if kind == "oedometric" else "q"
        if name not in data:
            data[name] = data["load"] / data["area"]
            derived[name] = "load / area"
    if "q" not in data and {"sig1", "sig3"} <= set(data):
        data["q"] = data["sig1"] - data["sig3"]
        derived["q"] = "sig1 - sig3"
    if "sig1" not in data and {"sig3", "q"} <= set(data) and kind != "oedometric":
        data["sig1"] = data["sig3"] + data["q"]
        derived["sig1"] = "sig3 + q"
    if "p" not in data and {"sig1", "sig3"} <= set(data):
        data["p"] = (data["sig1"] + 2.0 * data["sig3"]) / 3.0
        derived["p"] = "(sig1 + 2 sig3) / 3"
    return derived


def infer_kind(data, where) -> tuple[str, str]:
    """A test's kind from its columns, where they leave no doubt: ``drained`` when its
    volumetric strain changes, ``undrained`` when it has none but a pore pressure,
    ``oedometric`` when it has an axial stress and no deviator, mean stress or cell
    pressure. Anything else is refused (give the kind). Returns the kind and why."""
    shear = {"q", "p", "cell", "sig3", "load"} & set(data)
    lateral = {"q", "p", "cell", "sig3"} & set(data)
    if "epsv" in data and float(np.max(np.abs(data["epsv"]))) > 1e-9:
        return "drained", "its volumetric strain changes"
    if ({"u", "du"} & set(data)) and shear:  # (a volume change that stays put: none)
        return "undrained", "no volumetric strain, a pore pressure"
    if not shear and ({"sig1", "sig1_total"} & set(data)):
        return "oedometric", "an axial stress, no deviator, mean stress or cell pressure"
    if not lateral and "load" in data and "epsv" not in data and not ({"u", "du"} & set(data)):
        return "oedometric", "an axial load, no deviator, mean stress, cell or pore pressure"
    fail(where, f"cannot tell the kind of test from its columns ({', '.join(data)}): give it (kind = \"drained\", "
         "\"undrained\" or \"oedometric\"; --kind)")


def column_signs(sign, where) -> dict:
    """``{quantity: 1 or -1}`` from a reader's ``sign``: one number for every column of
    :data:`SIGNED` (``-1``: a tension-positive file), or a table of the quantities that
    flip alone (``{"epsv": -1}``: a volumetric strain written dilation positive)."""
    def is_sign(s):
        return not isinstance(s, bool) and isinstance(s, (int, float)) and float(s) in (1.0, -1.0)

    if not isinstance(sign, dict):
        if not is_sign(sign):
            fail(where, f"sign = {sign!r}; use 1 (compression positive) or -1 (tension positive), or a table of "
                 "the quantities that flip alone (sign = {epsv = -1})")
        return dict.fromkeys(SIGNED, float(sign))
    for name, s in sign.items():
        if name not in SIGNED:
            fail(where, f"sign.{name}: not a quantity with a sign (use one of {', '.join(sorted(SIGNED))})")
        if not is_sign(s):
            fail(where, f"sign.{name} = {s!r}; use 1 or -1")
    return {name: float(s) for name, s in sign.items()}


def read_csv_tests(path, kind, columns=None, units=None, sign=1.0, strain="logarithmic", test_id=None,
                   p0=None, e0=None, meta=None, e_range=E_RANGE, only=None, specimen=None,
                   stage=None) -> list[LabTest]:
    """Read one or several tests from a CSV file with a header line.

    Args:
        path: the file (it may start with a UTF-8 byte-order mark, as spreadsheet
            programs write).
        kind: ``drained``, ``undrained`` or ``oedometric``; ``auto``: each test's from its
            columns where they leave no doubt (:func:`infer_kind`).
        columns: granjax name -> the file's header (with or without its unit), for
            headers :data:`HEADER_NAMES` does not know.
        units: granjax name -> unit (``%``, ``-``, ``kPa``, ``MPa``, ``Pa``, ``bar``, ``psi``,
            ``kN``, ``cm2``, ...), over what the header states.
        sign: -1 for a tension-positive file; a table ``{"epsv": -1}`` flips those
            quantities alone (:func:`column_signs`).
        strain: ``"engineering"`` or ``"logarithmic"`` (how the file's strains are meant).
        test_id: the header of a column holding several tests.
        p0: the initial mean stress; else ``meta[test]["p0"]``, else the first row's ``p``.
        e0: the initial void ratio; else ``meta[test]["e0"]``, else the first row's ``e``.
        meta: ``{test id: {"p0": .., "e0": ..}}``.
        e_range: the plausible void ratios (default :data:`E_RANGE`); a value outside is
            an error naming the line.
        only: the test ids to read, chosen before any row is read and checked (a bad test
            outside them stops nothing).
        specimen: the specimen's ``height`` and ``diameter`` (mm, or ``"10 cm"``), over
            what the lines above the header state: a displacement, a volume change or a
            load column is read over them (:mod:`._specimen`).
        stage: of a file that holds a test's stages (a ``Stage Number`` column), the one
            to read (default: the last, the shearing); the dimensions and the void ratio
            the file states before its first stage are carried to the stage's start.

    Returns:
        The tests, each checked (:func:`~granjax.calibration._labtest.check_test`), with
        how its columns were read in ``reading``.
    """
    path = Path(path)
    where = str(path)
    if kind not in KINDS + ("auto",):
        fail(where, f"kind = {kind!r}; use one of {', '.join(KINDS)}, or 'auto' (read from the columns)")
    if strain not in ("engineering", "logarithmic"):
        fail(where, f"strain = {strain!r}; use 'engineering' or 'logarithmic'")
    if not path.exists():
        fail(where, "file not found")
    signs = column_signs(sign, where)
    columns = {k: v for k, v in (columns or {}).items() if k != "test_id"}
    units = {k: str(v) for k, v in (units or {}).items()}
    e_range = check_e_range(e_range)
    header, body, how, above = read_rows(path, where, known=lambda name: name_key(name) in _BY_KEY)
    comma = how["decimal"] == ","
    stated = stated_void_ratio(above, comma)
    stage_col, body, before, stage_said = select_stage(header, body, stage, where, comma)
    id_col = None
    if test_id is not None:
        if test_id not in header:
            fail(where, f"missing test-id column {test_id!r}; header has {', '.join(header)}")
        id_col = header.index(test_id)
    present = map_columns(header, columns, where)
    if id_col is not None:
        present = {n: j for n, j in present.items() if j != id_col}
    if not present:
        if not any(header):
            fail(where, "no header: the file holds no line of column names above its data")
        cells = ", ".join(repr(h) for h in header if h)
        fail(where, f"no column of the header (line {how.get('header_line', 1)}: {cells}) is a quantity granjax "
             f"reads: map each with columns.NAME = \"HEADER\" (or --columns NAME=HEADER; columns.eps1 = "
             f"{next(h for h in header if h)!r}, say), NAME one of {', '.join(HEADER_NAMES)}")
    for name in units:
        if name not in present:
            fail(where, f"units.{name}: no column read as {name!r} (read: {', '.join(present) or 'none'})")
    unit_table = column_units(header, present, units, where)
    groups, lines = _group_rows(body, header, present, id_col, path.stem, only, where, comma)
    dims = specimen_of(specimen, above, comma, where) if needs_specimen(present) else {}
    if before:
        dims, stated = _at_stage_start(dims, stated, _change(before[0][1], body[0][1], present, unit_table, signs,
                                                             comma), e0 is None and "e" not in present, stage_said,
                                       where)
    reading = {"columns": {n: header[j] for n, j in present.items()}, "units": unit_table,
               "unread": [h for j, h in enumerate(header)
                          if j not in present.values() and j not in (id_col, stage_col)],
               "file": how, **({"stage": stage_said} if stage_said else {})}
    tests = []
    for tid, g in groups.items():
        here = f"{where} ({tid})"
        data = _in_granjax_units(g, unit_table, signs, strain, here)
        names = {n: header[j] for n, j in present.items()}
        derived = measured_strains(data, dims, names, here)
        mine, why = (kind, None) if kind != "auto" else infer_kind(data, here)
        derived.update(corrected_area(data, mine, dims, names, here))
        derived.update(effective_stresses(data, mine, here))
        for name in NEEDED[mine]:
            if name not in data:
                fail(where, f"missing column for {name!r} (a {mine} test needs {', '.join(NEEDED[mine])}); header "
                     f"has {', '.join(header)}; map it with columns.{name} = \"...\" (or --columns {name}=...)")
        m = (meta or {}).get(tid, {})
        p_start = p0 if p0 is not None else m.get("p0")
        if p_start is None:
            p_start = data["p"][0] if "p" in data else max(data["sig1"][0], 1.0)
        e_start = e0 if e0 is not None else m.get("e0", data["e"][0] if "e" in data else None)
        e_line = {}
        if e_start is None and stated is not None and len(groups) == 1:  # (not one for several tests)
            e_start, e_line = stated[0], {"e0": stated[1]}
        if mine == "oedometric" and "e" not in data and e_start is not None:
            data["e"], derived["e"] = oedometer_void_ratio(data["eps1"], float(e_start))
        test = LabTest(id=tid, kind=mine, data=data, p0=float(p_start),
                       e0=None if e_start is None else float(e_start), source=where, meta=dict(m),
                       lines=np.asarray(lines[tid]),
                       reading=dict(reading, derived=derived, **e_line, **({"kind": why} if why else {})))
        test = seat(test, here)
        if test.e0 is None:
            fail(here, "no initial void ratio: give an 'e' column, a line 'e0: ...' above the header, meta or e0")
        check_test(test, here, e_range)
        tests.append(test)
    return tests


def _in_granjax_units(group, unit_table, signs, strain, where) -> dict:
    """A test's columns (``{name: values}``) in granjax's units and sign, its strains
    logarithmic."""
    data = {}
    for name, vals in group.items():
        col = np.asarray(vals, dtype=float)
        if name in unit_table:
            col = col * unit_of(unit_table[name]["unit"], where)[1]
        if name in SIGNED:
            col = signs.get(name, 1.0) * col
        if name in STRAINS and strain == "engineering":
            col = log_strain(col)
        data[name] = col
    return data


def _at_stage_start(dims, stated, change, e_from_line, stage_said, where):
    """The specimen's dimensions and the stated void ratio carried to the start of the
    stage read (:func:`~._specimen.carried_to_stage`); a warning where the void ratio
    is the file's initial one and it cannot be carried (no volume change column)."""
    dims, stated = carried_to_stage(dims, stated, change)
    if stated is not None and stated[2] and e_from_line:
        warnings.warn(f"{where}: e0 from {stated[1]} is the void ratio before the stages the file holds before "
                      f"{stage_said.split(' of ')[0]}; without a volume change column it is not carried to that "
                      "stage's start: give e0 (the void ratio after consolidation)", DataWarning, stacklevel=3)
    return dims, stated


def _change(first, start, present, unit_table, signs, comma) -> dict:
    """``{name: change}`` of the raw measurements (displacement, volume change: metres,
    m³) between two rows, in granjax's sign (those whose cells are numbers)."""
    change = {}
    for name, j in present.items():
        if name in RAW_STRAINS and j < min(len(first), len(start)):
            try:
                change[name] = [number(start[j].strip(), comma) - number(first[j].strip(), comma)]
            except ValueError:
                continue
    return {name: float(v[0]) for name, v in _in_granjax_units(change, unit_table, signs, "logarithmic", "").items()}


def _group_rows(body, header, present, id_col, default_id, only, where, decimal_comma=False):
    """The rows' numbers per test (``{id: {name: [values]}}``) and their file lines."""
    groups: dict[str, dict[str, list]] = {}
    lines: dict[str, list[int]] = {}
    for k, row in body:
        if len(row) < len(header):
            fail(f"{where}:{k}", f"{len(row)} cells, the header has {len(header)}")
        tid = row[id_col].strip() if id_col is not None else default_id
        if only is not None and tid not in only:
            continue
        g = groups.setdefault(tid, {n: [] for n in present})
        lines.setdefault(tid, []).append(k)
        for name, j in present.items():
            cell = row[j].strip()
            try:
                val = number(cell, decimal_comma)
            except ValueError:
                fail(f"{where}:{k}", f"non-numeric cell {cell!r} in column {header[j]!r}")
            if math.isnan(val):
                fail(f"{where}:{k}", f"NaN in column {header[j]!r}")
            g[name].append(val)
    if only is not None and set(only) - set(groups):
        fail(where, f"tests {', '.join(sorted(set(only) - set(groups)))} not found in the file")
    if not groups:
        fail(where, "no data rows")
    return groups, lines
