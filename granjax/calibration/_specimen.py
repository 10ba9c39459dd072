"""A triaxial or oedometer specimen's raw measurements read as strains and stresses.

Lab software writes what its transducers measured: the axial displacement of the loading
ram (or an oedometer's settlement), the volume of water the specimen took in or gave off,
the load cell's force; and the specimen's dimensions on the lines above the header
(``Initial height (mm): 100``, ``Diameter,50,mm``) or nowhere (the lab sheet has them).
From the specimen's height ``H0`` and diameter ``D0`` at the first row:

* ``eps1 = disp / H0`` and ``epsv = dvol / V0`` (``V0 = pi D0^2 H0 / 4``), both
  engineering strains from the first row (compression positive), read as granjax's
  logarithmic strains;
* the cross-section a load acts on, for a right cylinder that keeps its volume's shape:
  ``A = A0 (1 - epsv) / (1 - eps1)`` (``A0 = pi D0^2 / 4``; engineering strains, ``epsv = 0``
  for an undrained test); an oedometer's is its ring's, ``A0``.

Dimensions given in a recipe (``specimen = {height = 100, diameter = 50}``, in mm, or
with a unit: ``"10 cm"``) or on the command line (``--specimen height=100``) win over
those the file states; the dimensions at the start of shearing (after consolidation)
over the initial ones.
"""

from __future__ import annotations

import math

import numpy as np

from ._csv_layout import first_stated, number_and_unit, stated_values
from ._labtest import fail, log_strain, unit_of

#: The names a lab file gives a specimen's dimension on a line above its header, in the
#: order they are preferred: at the start of shearing (after consolidation) before the
#: initial one.
STATED_DIMENSIONS = {
    "height": (("height after consolidation", "consolidated height", "height before shearing",
                "height at start of shearing", "hc", "h_c"),
               ("initial height", "initial sample height", "initial specimen height", "sample height",
                "specimen height", "height", "h0", "h_0")),
    "diameter": (("diameter after consolidation", "consolidated diameter", "diameter before shearing",
                  "diameter at start of shearing", "dc", "d_c"),
                 ("initial diameter", "initial sample diameter", "initial specimen diameter", "sample diameter",
                  "specimen diameter", "diameter", "d0", "d_0")),
}
#: the unit of a dimension that states none (soil labs write millimetres)
DEFAULT_LENGTH_UNIT = "mm"
#: metres: a specimen's height or diameter lies between these (outside, a unit was misread)
DIMENSION_RANGE = (0.005, 1.0)


def _length(value, unit, where, label):
    """Metres of ``value`` (a number, or a string ``"100 mm"``) in ``unit`` (default
    :data:`DEFAULT_LENGTH_UNIT`), checked against :data:`DIMENSION_RANGE`."""
    if isinstance(value, str):
        got = number_and_unit(value, "," in value)
        if got is None:
            fail(where, f"{label} = {value!r}: a length is a number (mm) or a number and its unit ('10 cm')")
        value, unit = got[0], got[1] or unit
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        fail(where, f"{label} = {value!r}: a length is a number (mm) or a number and its unit ('10 cm')")
    dim, factor = unit_of(unit or DEFAULT_LENGTH_UNIT, f"{where}: {label}")
    if dim != "length":
        fail(where, f"{label}: unit {unit!r} is not a length (mm, cm, m, in)")
    metres = float(value) * factor
    if not DIMENSION_RANGE[0] <= metres <= DIMENSION_RANGE[1]:
        fail(where, f"{label} = {value:g} {unit or DEFAULT_LENGTH_UNIT}: a specimen is {1e3 * DIMENSION_RANGE[0]:g} mm "
             f"to {DIMENSION_RANGE[1]:g} m; give its unit")
    return metres


def specimen_of(given, above, decimal_comma, where) -> dict:
    """``{"height": (metres, from, initial), "diameter": ...}`` (those known): from
    ``given`` (a recipe's ``specimen`` table, the command line's ``--specimen``: at the
    first row read), else from the lines ``above`` the header (:data:`STATED_DIMENSIONS`;
    ``initial``: the specimen's before any stage, not after consolidation)."""
    given = dict(given or {})
    for key in given:
        if key not in STATED_DIMENSIONS:
            fail(where, f"specimen.{key}: not a specimen dimension (use height, diameter)")
    found = stated_values(above, decimal_comma)
    out = {}
    for key, tiers in STATED_DIMENSIONS.items():
        if key in given:
            out[key] = (_length(given[key], None, where, f"specimen.{key}"), "given", False)
            continue
        hit = first_stated(found, tiers)
        if hit is not None:
            value, unit, said, tier = hit
            out[key] = (_length(value, unit, where, f"the specimen's {key} ({said})"), said, tier == 1)
    return out


def carried_to_stage(specimen, e0, change):
    """The specimen's dimensions, and its void ratio ``e0`` (``(value, said, initial)`` or
    ``None``), at the start of the stage read, where the file states them before its first
    stage (``initial``) and holds the stages before: less the axial displacement and the
    volume change ``change`` (``{"disp": metres, "dvol": m³}``, engineering, compression
    positive) between the file's first row and the stage's. Returns them as
    :func:`specimen_of` and the stated void ratio give them."""
    out = dict(specimen)
    h, d = (specimen.get(k, (None,))[0] for k in ("height", "diameter"))
    volume = math.pi / 4.0 * d**2 * h if h is not None and d is not None else None
    if h is not None and specimen["height"][2] and "disp" in change:
        out["height"] = (h - change["disp"], f"{specimen['height'][1].split(':')[0]}, carried to the stage's start "
                         f"(ΔH = {1e3 * change['disp']:.4g} mm before it)", False)
    if volume is not None and specimen["diameter"][2] and "dvol" in change:
        left = volume - change["dvol"]
        out["diameter"] = (math.sqrt(4.0 * left / (math.pi * out["height"][0])),
                           f"{specimen['diameter'][1].split(':')[0]}, carried to the stage's start (ΔV = "
                           f"{1e6 * change['dvol']:.4g} cm3 before it)", False)
    if e0 is not None and e0[2] and volume is not None and "dvol" in change:
        strain = change["dvol"] / volume
        e0 = (e0[0] - (1.0 + e0[0]) * strain, f"{e0[1]}, carried to the stage's start (ΔV/V0 = "
              f"{100 * strain:.3g} % before it)", False)
    return out, e0


#: the raw measurements a strain is read from where a file has no column of that strain
RAW_STRAINS = {"disp": "eps1", "dvol": "epsv"}
#: the columns beside which a load is read without the dimensions: its area, or a stress of its own
LOAD_READ_ALONE = {"area", "q", "sig1", "sig1_total"}


def needs_specimen(names) -> bool:
    """Whether a file of the columns ``names`` is read over the specimen's dimensions: a
    raw displacement or volume change (:func:`measured_strains`), or a load without an
    area or a stress of its own (:func:`corrected_area`)."""
    names = set(names)
    return bool(names & set(RAW_STRAINS)) or ("load" in names and not names & LOAD_READ_ALONE)


def _needs(specimen, keys, column, where):
    missing = [k for k in keys if k not in specimen]
    if missing:
        fail(where, f"column {column!r} needs the specimen's {' and '.join(missing)}: state it above the header "
             f"('Initial {missing[0]} (mm): ...'), or give specimen = {{{', '.join(f'{k} = ...' for k in keys)}}} "
             f"(mm) in the [[data]] table (--specimen {missing[0]}=... on the command line)")


def _describe(specimen, keys):
    return ", ".join(f"{'H0' if k == 'height' else 'D0'} = {1e3 * specimen[k][0]:.5g} mm"
                     f"{'' if specimen[k][1] == 'given' else ' from ' + specimen[k][1].split(':')[0]}" for k in keys)


def measured_strains(data, specimen, columns, where) -> dict:
    """``eps1`` from an axial displacement ``disp`` and ``epsv`` from a volume change
    ``dvol`` (each from its first row, over ``H0`` and ``V0``), where the file has no
    strain column of its own; returns ``{name: formula}`` of what was computed."""
    derived = {}
    if "eps1" not in data and "disp" in data:
        _needs(specimen, ("height",), columns.get("disp", "disp"), where)
        data["eps1"] = log_strain((data["disp"] - data["disp"][0]) / specimen["height"][0])
        derived["eps1"] = f"disp / H0 ({_describe(specimen, ('height',))})"
    if "epsv" not in data and "dvol" in data:
        _needs(specimen, ("height", "diameter"), columns.get("dvol", "dvol"), where)
        volume = math.pi / 4.0 * specimen["diameter"][0] ** 2 * specimen["height"][0]
        data["epsv"] = log_strain((data["dvol"] - data["dvol"][0]) / volume)
        derived["epsv"] = f"dvol / V0 ({_describe(specimen, ('height', 'diameter'))})"
    return derived


def corrected_area(data, kind, specimen, columns, where) -> dict:
    """The area an axial ``load`` acts on, where the file has no area, deviator or axial
    stress column: a triaxial specimen's ``A0 (1 - epsv) / (1 - eps1)`` (engineering
    strains), an oedometer's ``A0``."""
    if "load" not in data or LOAD_READ_ALONE & set(data):
        return {}
    _needs(specimen, ("diameter",), columns.get("load", "load"), where)
    a0 = math.pi / 4.0 * specimen["diameter"][0] ** 2
    if kind == "oedometric":
        data["area"] = np.full_like(data["load"], a0)
        return {"area": f"A0 ({_describe(specimen, ('diameter',))})"}
    eng = {k: -np.expm1(-data[k]) if k in data else np.zeros_like(data["load"]) for k in ("eps1", "epsv")}
    data["area"] = a0 * (1.0 - eng["epsv"]) / (1.0 - eng["eps1"])
    return {"area": f"A0 (1 - epsv) / (1 - eps1) ({_describe(specimen, ('diameter',))})"}


def oedometer_void_ratio(eps1, e0):
    """An oedometer's void ratio from its axial strain (no lateral strain: the volumetric
    strain is the axial one) and its void ratio ``e0`` at the first row: ``e = e0 -
    (1 + e0) (1 - exp(-(eps1 - eps1[0])))`` (logarithmic ``eps1``). Returns it and its
    formula."""
    eng = -np.expm1(-(np.asarray(eps1, dtype=float) - float(eps1[0])))
    return e0 - (1.0 + e0) * eng, "e0 - (1 + e0) (1 - exp(-eps1)), from the first row (no lateral strain)"
