"""A measured lab test in granjax's convention (:class:`LabTest`), and the checks every
reader applies to it: columns present and finite, a monotonic control, plausible void
ratios, stresses and strains, the path a drained test follows and its direction.

Every reader (:mod:`._kfs`, :mod:`._lab_csv`) returns :class:`LabTest` objects:
compression positive, kPa, **logarithmic** strain (engineering strains are converted with
``eps_log = -ln(1 - eps_eng)``, per component and for the volumetric strain), void ratio
``e``. Errors name the file, the line and the column; suspicious data gives a
``DataWarning`` (never silence).

- ``kind = "drained"``: columns ``eps1, epsv, q, p`` (and ``e`` when given), from an
  isotropic state ``p0``; the stress the test holds constant (the cell pressure
  ``sigma3``, the axial stress ``sigma1`` or ``p``) is read from its stresses
  (:func:`held_stress`).
- ``kind = "undrained"``: ``eps1, q, p`` (and ``u``).
- ``kind = "oedometric"``: ``sig1, eps1`` (and ``e``).

Drained and undrained tests are compression (``eps1`` rising) or extension (``eps1``
falling, :attr:`LabTest.direction`), each simulated, fitted and scored along its own path.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from .._status import ConfigError
from ._kinds import OEDOMETER_SEATING_STRESS, TEST_KINDS

NEEDED = {name: k.needed for name, k in TEST_KINDS.items()}

STRAINS = ("eps1", "epsv", "eps3", "epsq")
STRESSES = ("q", "p", "sig1", "sig3", "u")
#: Units a lab file may state (lower case, spaces removed), as ``(dimension, factor)`` to
#: granjax's: strain as a fraction, stress in kPa, force in kN, area in m², a length in m
#: and a volume in m³ (a specimen's dimensions, displacement and volume change).
UNITS = {
    "%": ("strain", 0.01), "percent": ("strain", 0.01), "-": ("strain", 1.0), "fraction": ("strain", 1.0),
    "mm/mm": ("strain", 1.0), "m/m": ("strain", 1.0),
    "kpa": ("stress", 1.0), "mpa": ("stress", 1000.0), "pa": ("stress", 1e-3), "kn/m2": ("stress", 1.0),
    "kn/m²": ("stress", 1.0), "kn/m^2": ("stress", 1.0), "n/mm2": ("stress", 1000.0), "n/mm²": ("stress", 1000.0),
    "bar": ("stress", 100.0), "psi": ("stress", 6.894757), "kgf/cm2": ("stress", 98.0665),
    "kn": ("force", 1.0), "n": ("force", 1e-3),
    "m2": ("area", 1.0), "m²": ("area", 1.0), "cm2": ("area", 1e-4), "cm²": ("area", 1e-4), "mm2": ("area", 1e-6),
    "mm²": ("area", 1e-6),
    **{u: ("length", f) for u, f in {"m": 1.0, "cm": 0.01, "mm": 1e-3, "µm": 1e-6, "um": 1e-6, "in": 0.0254}.items()},
    **{u: ("volume", f) for u, f in (("m3", 1.0), ("m³", 1.0), ("l", 1e-3), ("cm3", 1e-6), ("cm³", 1e-6),
                                     ("ml", 1e-6), ("cc", 1e-6), ("mm3", 1e-9), ("mm³", 1e-9))},
}
#: kPa: the largest |mean stress| (oedometers: |sigma1|) of a soil test lies between these;
#: outside, a unit was misread (MPa read as kPa, Pa read as kPa).
STRESS_RANGE = (1.0, 50_000.0)


def unit_of(unit: str, where: str):
    """``(dimension, factor)`` of a unit's name (any case, spaces ignored)."""
    key = unit.strip().lower().replace(" ", "")
    if key not in UNITS:
        fail(where, f"unknown unit {unit!r} (known: %, -, fraction, kPa, MPa, Pa, kN/m2, N/mm2, bar, psi, kN, N, "
             "m2, cm2, mm2, mm, cm, m, in, mm3, cm3, ml, l)")
    return UNITS[key]


#: What each drained path holds constant (:attr:`LabTest.held`), as the reports name it.
DRAINED_PATHS = {
    "sig3": "constant cell pressure (axial loading or unloading)",
    "sig1": "constant axial stress (lateral loading or unloading)",
    "p": "constant mean stress",
}
#: The largest change of the held stress, relative to the change of ``q``, that a drained
#: test may show (a cell pressure drifting by a tenth of the deviator is still constant).
HELD_TOLERANCE = 0.1


def principal_stresses(columns):
    """``(sigma1, sigma3)`` of an axisymmetric test from its ``p`` and ``q`` columns
    (``sigma1 = p + 2q/3``, ``sigma3 = p - q/3``): a lab test's data or a model's curve."""
    p, q = (np.asarray(columns[k], dtype=float) for k in ("p", "q"))
    return p + 2.0 * q / 3.0, p - q / 3.0


def held_stress(data, where="drained test") -> str:
    """Which stress a drained axisymmetric test holds constant, read from its ``q`` and
    ``p`` (:func:`principal_stresses`): the one of ``sig3``, ``sig1``
    and ``p`` that changes least, if it changes by at most :data:`HELD_TOLERANCE` of
    ``q``'s change. A test that holds none of them is refused (its path is not one a
    drained stage of granjax reproduces)."""
    q, p = (np.asarray(data[k], dtype=float) for k in ("q", "p"))
    dq = float(np.max(np.abs(q - q[0])))
    if not dq > 0:
        return "sig3"
    s1, s3 = principal_stresses(data)
    stresses = {"sig3": s3, "sig1": s1, "p": p}
    change = {k: float(np.max(np.abs(x - x[0]))) / dq for k, x in stresses.items()}
    best = min(change, key=change.get)
    if change[best] > HELD_TOLERANCE:
        fail(where, "the stresses hold neither the cell pressure, the axial stress nor p constant (while q "
              f"changes by {dq:.4g} kPa, sigma3 changes by {change['sig3'] * dq:.4g}, sigma1 by "
              f"{change['sig1'] * dq:.4g}, p by {change['p'] * dq:.4g} kPa): not a drained triaxial path granjax "
              "can reproduce from the file (check the q and p columns and their units)")
    return best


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
    #: a drained test's constant stress (``"sig3"``, ``"sig1"`` or ``"p"``,
    #: :data:`DRAINED_PATHS`); ``None``: read from its stresses (:func:`held_stress`)
    held: str | None = None
    #: how the reader read the file: ``columns`` (granjax name -> the file's header),
    #: ``units`` (name -> unit and where it came from), ``derived`` (name -> formula),
    #: ``unread`` (headers not read), ``dropped`` (rows dropped, and why)
    reading: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.held is not None and self.held not in DRAINED_PATHS:
            raise ConfigError(f"test {self.id!r}: held = {self.held!r}; use one of {', '.join(DRAINED_PATHS)}")

    @property
    def path(self) -> str:
        """What a drained test holds constant (:attr:`held`, else read from its stresses)."""
        return self.held or held_stress(self.data, f"{self.source or 'test'} ({self.id})")

    @property
    def n(self):
        return len(next(iter(self.data.values())))

    @property
    def direction(self) -> int:
        """+1 for compression (the control rises from its first value to its last), -1 for
        extension (``eps1`` falls); an oedometer's segments carry their own directions."""
        if self.kind == "oedometric":
            return 1
        ctrl = self.data[self.control]
        return 1 if float(ctrl[-1]) >= float(ctrl[0]) else -1

    @property
    def control(self):
        """The controlling variable the model is compared on."""
        return TEST_KINDS[self.kind].control


def specific_volume(t: LabTest):
    """Specific volume ``v = 1 + e`` along a test: measured, else from ``e0`` and ``epsv``
    (``dv = -v depsv``; an oedometer's ``epsv = eps1``), constant in an undrained test."""
    if "e" in t.data:
        return 1.0 + np.asarray(t.data["e"], dtype=float)
    if t.kind == "undrained":
        return np.full(t.n, 1.0 + t.e0)
    strain = t.data["epsv"] if t.kind == "drained" else t.data["eps1"]
    return (1.0 + t.e0) * np.exp(-np.asarray(strain, dtype=float))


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
        fail(where, f"test {test.id!r}: sig1 never reaches the seating stress {seat_at:g} kPa (largest "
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


def fail(where, msg):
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
        fail(where, f"{e_range!r}: expected [lo, hi]")
    if not (0.0 < lo < hi):
        fail(where, f"{[lo, hi]}: expected 0 < lo < hi")
    return lo, hi


def _column(test: LabTest, name):
    header = test.reading.get("columns", {}).get(name)
    return f"column {header!r} (read as {name})" if header and header != name else f"column {name!r}"


def _unit(test: LabTest, name, default):
    return test.reading.get("units", {}).get(name, {}).get("unit", default)


def _hint(name, unit):
    return f"units.{name} = \"{unit}\" in the [[data]] table, or --units {name}={unit}"


def check_plausible(test: LabTest, where):
    """Refuse what no soil test can show, naming the column and the likely unit or sign:
    a strain beyond 100 % (a column in % read as fractions), a largest mean stress (an
    oedometer's sigma1) outside :data:`STRESS_RANGE` (MPa or Pa read as kPa), a negative
    one (a tension-positive file)."""
    for name in STRAINS:
        if name not in test.data:
            continue
        big = float(np.max(np.abs(test.data[name])))
        if big > 1.0:
            unit = _unit(test, name, "-")
            likely = f"; is it in %? ({_hint(name, '%')})" if unit != "%" else "; check the column and its unit"
            fail(where, f"test {test.id!r}: {_column(test, name)} reaches a strain of {100 * big:.4g} % (read as "
                 f"{'%' if unit == '%' else 'a fraction'}), which no soil test reaches{likely}")
    name = "sig1" if test.kind == "oedometric" else "p"
    x = np.asarray(test.data[name], dtype=float)
    if float(np.median(x)) < 0:
        fail(where, f"test {test.id!r}: {_column(test, name)} is negative ({float(x.min()):.4g} to "
             f"{float(x.max()):.4g} kPa); granjax reads compression positive: is the file tension-positive? "
             "(sign = -1 in the [[data]] table, or --sign -1)")
    big, (lo, hi) = float(np.max(np.abs(x))), STRESS_RANGE
    unit = _unit(test, name, "kPa")
    if big < lo:
        fail(where, f"test {test.id!r}: {_column(test, name)} never exceeds {big:.4g} kPa (read in {unit}): too "
             f"small for a soil test; is it in MPa? ({_hint(name, 'MPa')})")
    if big > hi:
        fail(where, f"test {test.id!r}: {_column(test, name)} reaches {big:.4g} kPa (read in {unit}): too large "
             f"for a soil test; is it in Pa? ({_hint(name, 'Pa')})")


#: the axial strain over which a drained compression is looked at for its first, contractant
#: volumetric response (:func:`warn_dilation_positive`)
EARLY_STRAIN = 0.005


def warn_dilation_positive(test: LabTest, where):
    """Warn where a drained compression at constant cell pressure or mean stress shows a
    volumetric strain that falls from the start: never above its first value over the
    first :data:`EARLY_STRAIN` of axial strain (or the first three rows, where fewer are
    in it), and below it by more than a hundredth of a percent. Every such test
    contracts at first (p rises elastically, or the stress ratio starts at zero, below
    the characteristic state), so the file's volumetric strain is most likely dilation
    positive, where granjax reads contraction positive."""
    if test.kind != "drained" or test.direction < 0 or test.held not in ("sig3", "p") or "epsv" not in test.data:
        return
    eps1, epsv = (np.asarray(test.data[k], dtype=float) for k in ("eps1", "epsv"))
    strain = np.abs(eps1 - eps1[0])
    early = strain <= EARLY_STRAIN
    if early.sum() < 3:  # coarse rows: the first three, where they stay near the start
        if eps1.size < 3 or strain[2] > 4 * EARLY_STRAIN:
            return
        early = np.arange(eps1.size) < 3
    dv = epsv[early] - epsv[0]
    if float(dv.max()) <= 0.0 and float(dv.min()) < -1e-4:
        reach = 100 * float(strain[early].max())
        name = "dvol" if "epsv" in test.reading.get("derived", {}) else "epsv"  # (read from a volume change)
        warnings.warn(f"{where}: test {test.id!r}: {_column(test, name)} falls from the start of compression (to "
                      f"{100 * float(dv.min()):.3g} % by {reach:.3g} % of axial strain), where a sand contracts "
                      "first: granjax reads contraction positive; if the file's volumetric strain is dilation "
                      f"positive, give sign = {{{name} = -1}} in its [[data]] table (or --sign {name}=-1)",
                      DataWarning, stacklevel=3)


def check_test(test: LabTest, where, e_range=E_RANGE):
    for name in NEEDED[test.kind]:
        if name not in test.data:
            fail(where, f"missing column {name!r} for a {test.kind} test (has {', '.join(test.data)})")
    for name, col in test.data.items():
        bad = np.flatnonzero(~np.isfinite(col))
        if bad.size:
            fail(where, f"column {name!r} has a NaN or infinite value at data row {bad[0] + 1}")
    if test.n < 3:
        fail(where, f"only {test.n} data rows; need at least 3")
    check_plausible(test, where)
    ctrl = test.data[test.control]
    span = float(np.max(ctrl) - np.min(ctrl))
    if span < MIN_CONTROL_RANGE[test.control]:
        fail(where, f"test {test.id!r}: the control variable {test.control!r} has no range "
              f"(from {float(np.min(ctrl)):g} to {float(np.max(ctrl)):g}; a {test.kind} test needs at least "
              f"{MIN_CONTROL_RANGE[test.control]:g}): nothing to compare the model on")
    if np.unique(ctrl).size < 3:
        fail(where, f"test {test.id!r}: only {np.unique(ctrl).size} distinct values of {test.control!r}; "
              "need at least 3")
    if test.kind != "oedometric":
        # Logger noise makes small backward steps; a real reversal (> 1 % of the range) is an error.
        d = test.direction
        running = np.maximum.accumulate(d * ctrl)
        back = running - d * ctrl
        span = max(float(running[-1] - d * ctrl[0]), 1e-12)
        if np.any(back > 0.01 * span):
            i = int(np.flatnonzero(back > 0.01 * span)[0])
            way = "rises (compression)" if d > 0 else "falls (extension)"
            fail(where, f"test {test.id!r}: control variable {test.control!r} is not monotonic: it {way} from "
                  f"{ctrl[0]:g} to {ctrl[-1]:g} but turns back to {ctrl[i]:g} after reaching {d * running[i]:g} "
                  f"(data row {i + 1}); a test is one monotonic path (cycles: split the file into one test per "
                  "branch)")
        keep = d * ctrl >= running
        if not np.all(keep):
            warnings.warn(f"{where}: {int((~keep).sum())} row(s) where {test.control} steps back by less than "
                          f"1 % of its range (logger noise) were dropped", DataWarning, stacklevel=3)
            test.data = {k: v[keep] for k, v in test.data.items()}
            if test.lines is not None:
                test.lines = test.lines[keep]
            test.reading = dict(test.reading, dropped=f"{int((~keep).sum())} row(s) where {test.control} steps back "
                                "(logger noise)")
    if test.kind == "drained" and test.held is None:
        test.held = held_stress(test.data, f"{where}: test {test.id!r}")
    warn_dilation_positive(test, where)
    lo, hi = e_range
    widen = "; set e_range = [lo, hi] in the [[data]] table for an unusual soil"
    if "e" in test.data:
        out = np.flatnonzero((test.data["e"] <= lo) | (test.data["e"] >= hi))
        if out.size:
            i = int(out[0])
            fail(_line(test, where, i), f"void ratio e = {test.data['e'][i]:g} is outside the plausible range "
                  f"({lo:g}, {hi:g}) for test {test.id!r}" + widen)
    if test.e0 is not None and not (lo < test.e0 < hi):
        fail(where, f"initial void ratio e0 = {test.e0:g} of test {test.id!r} is outside the plausible range "
              f"({lo:g}, {hi:g})" + widen)
    if not test.p0 > 0:
        fail(where, f"initial mean stress p0 = {test.p0:g} kPa must be > 0")


def column_lines(test: LabTest) -> list[str]:
    """How a file's columns were read (the same for each test of the file): each
    quantity's header and unit (and where the unit came from), what was computed, what
    was not read."""
    out = []
    how = test.reading.get("file", {})
    if how and (how.get("delimiter") != "," or how.get("decimal") != "." or how.get("units_row")
                or how.get("header_line")):
        at = how.get("header_line", 1)
        out.append(f"file: delimiter {how['delimiter']!r}, decimal {how['decimal']!r}"
                   + (f", header on line {at} (the {at - 1} line(s) above it not read)" if at > 1 else "")
                   + (", units on the line below the header" if how.get("units_row") else ""))
    cols, units = test.reading.get("columns", {}), test.reading.get("units", {})
    if cols:
        out.append("read: " + "; ".join(
            f"{name} <- {header!r}" + (f" [{units[name]['unit']}, {units[name]['from']}]" if name in units else "")
            for name, header in cols.items()))
    for name, formula in test.reading.get("derived", {}).items():
        out.append(f"computed: {name} = {formula}")
    if test.reading.get("stage"):
        out.append(f"rows: {test.reading['stage']}")
    if test.reading.get("e0"):
        out.append(f"e0 from {test.reading['e0']}")
    if test.reading.get("unread"):
        out.append("not read: " + ", ".join(repr(h) for h in test.reading["unread"]))
    return out


#: the unit ``describe`` shows a quantity that is neither a strain nor a stress in
_SHOWN = {"load": (1.0, " kN"), "area": (1e4, " cm2"), "disp": (1e3, " mm"), "dvol": (1e6, " cm3")}


def describe(test: LabTest) -> list[str]:
    """How a test was read, in lines for a person (``granjax inspect``, a calibration's
    log): its kind and path, its initial state, each column's header and unit, what was
    computed, what was not read, the ranges of what it holds."""
    way = "compression" if test.direction > 0 else "extension"
    path = (f"drained {way}, {DRAINED_PATHS[test.path]}" if test.kind == "drained"
            else f"undrained {way}" if test.kind == "undrained" else "oedometric")
    e0 = "unknown" if test.e0 is None else f"{test.e0:.4g}"
    why = f" (the kind read from the columns: {test.reading['kind']})" if test.reading.get("kind") else ""
    out = [f"{test.id} ({test.source or 'given'}): {path}{why}; p0 = {test.p0:.4g} kPa, e0 = {e0}, {test.n} rows"]
    out += ["  " + line for line in column_lines(test)]
    if test.reading.get("dropped"):
        out.append(f"  dropped: {test.reading['dropped']}")
    def span(n, v):
        k, unit = (100.0, " %") if n in STRAINS else (1.0, "") if n in ("e", "eta") else _SHOWN.get(n, (1.0, " kPa"))
        return f"{n} {k * float(np.min(v)):.4g} to {k * float(np.max(v)):.4g}{unit}"

    ranges = [span(n, v) for n, v in test.data.items()]
    out.append("  ranges: " + "; ".join(ranges))
    return out
