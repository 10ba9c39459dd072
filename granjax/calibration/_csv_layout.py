"""How a lab's CSV file is laid out, before any column is read as a quantity: its
delimiter and decimal mark, where its header is (lines a lab writes above it passed
over), a units line below the header, and a void ratio stated above it.

:mod:`._lab_csv` reads the quantities from what :func:`read_rows` returns.
"""

from __future__ import annotations

import csv
import re

from ._labtest import fail

_UNIT_IN_HEADER = re.compile(r"^(.*?)\s*[\(\[]\s*([^\)\]]*?)\s*[\)\]]\s*$")


def split_header(header: str) -> tuple[str, str | None]:
    """``"Axial strain (%)"`` -> ``("Axial strain", "%")``; no unit: ``(header, None)``."""
    m = _UNIT_IN_HEADER.match(header)
    return (m.group(1).strip(), m.group(2).strip() or None) if m else (header.strip(), None)


def name_key(name: str) -> str:
    """A header's name as it is compared: lower case, without spaces, underscores, hyphens
    and dots."""
    return re.sub(r"[\s_\-.]", "", name.lower())


#: The names a lab file gives the void ratio at the start of a test on a line above its
#: header (``Initial void ratio: 0.75``, ``e0 = 0.75``, ``Void ratio after
#: consolidation;0,75``), in the order they are preferred: the void ratio where the data
#: begin (after consolidation, before shearing) before an initial one.
STATED_VOID_RATIO = (("e0", "e_0", "void ratio after consolidation", "consolidated void ratio",
                      "void ratio before shearing", "void ratio at the start of shearing",
                      "void ratio at start of shear"),
                     ("initial void ratio", "void ratio", "e"))
_STATED = re.compile(r"^(.*?)\s*[:=]\s*(\S+)(?:\s+(.*))?$")
_NUMBER_AND_UNIT = re.compile(r"^([-+]?\d+(?:[.,]\d+)?(?:[eE][-+]?\d+)?)\s*([A-Za-zµμ%].*)$")


def _unit_token(text):
    """The unit at the start of ``text`` (``"cm (measured)"`` -> ``"cm"``), or ``None``."""
    token = text.split()[0].strip("()[]") if text and text.split() else ""
    return token or None


def number_and_unit(cell: str, decimal_comma: bool):
    """``(number, unit or None)`` of a cell ``100``, ``100 mm`` or ``100mm``; ``None`` where
    it is neither."""
    cell = cell.strip()
    if is_number(cell, decimal_comma):
        return number(cell, decimal_comma), None
    m = _NUMBER_AND_UNIT.match(cell)
    if m and is_number(m.group(1), decimal_comma):
        return number(m.group(1), decimal_comma), _unit_token(m.group(2))
    return None


def _stated_pair(row, decimal_comma):
    """``(name, number, unit or None)`` of a line ``name: value [unit]``, ``name = value``
    or ``name<delimiter>value[<delimiter>unit]`` (the unit also in the name's brackets,
    ``Initial height (mm): 100``, or beside the number, ``100 mm``); ``None`` where the
    line is not one."""
    cells = [c.strip() for c in row if c.strip()]
    if len(cells) == 1:
        m = _STATED.match(cells[0])
        cells = [c for c in m.groups() if c] if m else []
    if len(cells) < 2:
        return None
    name, unit = split_header(cells[0].rstrip(":= "))
    for j, c in enumerate(cells[1:], start=1):
        got = number_and_unit(c, decimal_comma)
        if got is not None:
            after = cells[j + 1] if j + 1 < len(cells) and not is_number(cells[j + 1], decimal_comma) else None
            return name, got[0], unit or got[1] or _unit_token(after)
    return None


#: the symbols a stated value's name may end in, whatever its language (the void ratio,
#: a specimen's height and diameter)
SYMBOLS = ("e0", "h0", "d0")


def stated_values(above, decimal_comma=False) -> dict:
    """``{name key: (number, unit or None, "line N: 'the line'")}`` of the lines above a
    header that state a value (:func:`_stated_pair`), the first line where two name one
    thing."""
    found = {}
    for k, row in above:
        pair = _stated_pair(row, decimal_comma)
        if pair is not None:
            name, value, unit = pair
            said = (value, unit, f"line {k}: {' | '.join(c.strip() for c in row if c.strip())!r}")
            found.setdefault(name_key(name), said)
            symbol = name_key(name.split()[-1]) if name.split() else ""
            if symbol in SYMBOLS:  # a name in another language that ends in the symbol: Anfangshöhe h0
                found.setdefault(symbol, said)
    return found


def first_stated(found, tiers):
    """``(number, unit, said, tier)``: the first of ``found`` (:func:`stated_values`) named
    in ``tiers`` (tuples of names, the preferred first; ``tier`` its index), or ``None``."""
    for tier, names in enumerate(tiers):
        hit = next((found[name_key(n)] for n in names if name_key(n) in found), None)
        if hit is not None:
            return hit + (tier,)
    return None


def stated_void_ratio(above, decimal_comma=False):
    """``(e0, "line N: 'the line'", initial)`` from the lines above a header
    (:data:`STATED_VOID_RATIO`, or a name in another language that ends in its symbol
    ``e0``: ``Anfangsporenzahl e0``), or ``None``; ``initial``: the void ratio the file
    starts from, not the one after consolidation."""
    hit = first_stated(stated_values(above, decimal_comma), STATED_VOID_RATIO)
    return None if hit is None else (hit[0], hit[2], hit[3] == 1)


#: the delimiters a lab file may use (spreadsheets in many locales write ';')
DELIMITERS = (",", ";", "\t")
#: the lines at the top of a file that its delimiter and decimal mark are read from (the
#: header and the first data rows are in them)
HEAD_LINES = 500
_DECIMAL_COMMA = re.compile(r"^[-+]?\d+,\d+(?:[eE][-+]?\d+)?$")


def number(cell: str, decimal_comma: bool) -> float:
    return float(cell.replace(",", ".") if decimal_comma else cell)


def is_number(cell: str, decimal_comma: bool) -> bool:
    try:
        number(cell, decimal_comma)
        return True
    except ValueError:
        return False


def delimiter_of(lines) -> str:
    """The delimiter a file's rows are written with: the one of :data:`DELIMITERS` that
    splits the longest run of consecutive lines into the same number of cells (the
    header and the data rows; lines a lab writes above them rarely match their count;
    a tie goes to ``,``)."""
    def longest_run(d):
        best = run = 0
        last = None
        for line in lines[:HEAD_LINES]:
            n = len(next(csv.reader([line], delimiter=d), [""])) - 1
            run = run + 1 if n >= 1 and n == last else (1 if n >= 1 else 0)
            last = n
            best = max(best, run)
        return best

    return max(DELIMITERS, key=lambda d: (longest_run(d), d == ","))


#: the consecutive number rows that mark where a file's data begin (fewer where the file
#: holds fewer)
DATA_RUN = 5


def _numbers_in(row, decimal_comma) -> int:
    return sum(is_number(c.strip(), decimal_comma) for c in row if c.strip())


def _is_data_row(row, decimal_comma) -> bool:
    """A row of numbers: two or more, and at most one cell of text (a test's id)."""
    cells = [c.strip() for c in row if c.strip()]
    numbers = _numbers_in(row, decimal_comma)
    return numbers >= 2 and len(cells) - numbers <= 1


def _known_names(row, known) -> int:
    """How many of a row's cells ``known`` takes for a quantity's name (its unit aside)."""
    return sum(bool(known(split_header(c.strip())[0])) for c in row if c.strip())


def _header_index(rows, decimal_comma, known):
    """``(header, units row or None)``: the indices in ``rows`` of the header and of a
    units line below it (no numbers, each cell short: ``[%]``, ``kPa``).

    The data begin at the first of :data:`DATA_RUN` consecutive rows of numbers (fewer
    where the file holds fewer); the header is the nearest line of names above them
    (two or more cells, no number), or the line of names above that one where the nearest
    is its units line: whichever reading gives the header more names granjax knows, the
    units line where they tie. Lines a lab writes above the header (the sample, the
    date, settings) are passed over. A file with no such rows: its first line, and a
    units line where the next one has no number (the errors then name what is wrong)."""
    filled = [k for k, r in enumerate(rows) if any(c.strip() for c in r)]
    data = [_is_data_row(rows[k], decimal_comma) for k in filled]
    run = min(DATA_RUN, sum(data))
    start = next((i for i in range(len(filled)) if run and all(data[i:i + run])), None)
    names = [i for i in range(start or 0) if _numbers_in(rows[filled[i]], decimal_comma) == 0
             and sum(bool(c.strip()) for c in rows[filled[i]]) >= 2]
    if start is None or not names:
        below = [k for k in filled if k > 0]
        return 0, (below[0] if below and _numbers_in(rows[below[0]], decimal_comma) == 0 else None)
    last = filled[names[-1]]
    above = filled[names[-1] - 1] if names[-1] - 1 in names else None
    cells = [c.strip() for c in rows[last] if c.strip()]
    if (above is not None and all(len(c) <= 12 for c in cells)
            and sum(bool(c.strip()) for c in rows[above]) >= len(cells)
            and _known_names(rows[above], known) >= _known_names(rows[last], known)):
        return above, last
    return last, None


def read_rows(path, where, known):
    """The header (stripped cells), the non-blank rows below it ``[(line, cells)]``, how
    the file is written, and the non-blank rows above the header ``[(line, cells)]``.

    How it is written: its delimiter (``,``, ``;`` or a tab: :func:`delimiter_of`), a
    decimal comma (numbers like ``0,25`` in a file not delimited by commas), the header's
    line where lines stand above it (:func:`_header_index`; ``known`` tells a quantity's
    name from other text), and a units row (a line below the header with no number, e.g.
    ``[%], [kPa]``), whose units join the header's names (``eps1 [%]``)."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        fail(where, f"not UTF-8 text (byte {exc.start}: {exc.reason}); save the file as UTF-8 CSV")
    lines = text.splitlines()
    delimiter = delimiter_of(lines)
    try:
        rows = list(csv.reader(lines, delimiter=delimiter))
    except csv.Error as exc:
        fail(where, f"not a readable CSV file ({exc})")
    if not rows:
        fail(where, "empty file")
    cells = [c.strip() for r in rows[:HEAD_LINES] for c in r if c.strip()]
    decimal_comma = delimiter != "," and any(_DECIMAL_COMMA.match(c) for c in cells)
    how = {"delimiter": {"\t": "tab"}.get(delimiter, delimiter), "decimal": "," if decimal_comma else "."}
    at, units_at = _header_index(rows, decimal_comma, known)
    header = [h.strip() for h in rows[at]]
    if at:
        how["header_line"] = at + 1
    below = (units_at if units_at is not None else at) + 1
    body = [(k, r) for k, r in enumerate(rows[below:], start=below + 1) if any(c.strip() for c in r)]
    if units_at is not None:
        units = [c.strip().strip("[]()").strip() for c in rows[units_at]]
        header = [h if split_header(h)[1] or j >= len(units) or not units[j] else f"{h} [{units[j]}]"
                  for j, h in enumerate(header)]
        how["units_row"] = True
    above = [(k + 1, r) for k, r in enumerate(rows[:at]) if any(c.strip() for c in r)]
    return header, body, how, above


#: The headers of a column that numbers a test's stages (saturation, consolidation,
#: shearing), as lab software exports a whole test in one file.
STAGE_NAMES = ("stage", "stage number", "stage no", "stage nr", "stage #", "stage id", "stage index")


def _stage_value(cell, decimal_comma):
    cell = cell.strip()
    return number(cell, decimal_comma) if is_number(cell, decimal_comma) else cell


def select_stage(header, body, stage, where, decimal_comma=False):
    """The rows of one stage of a file that holds several (a column named in
    :data:`STAGE_NAMES`): ``stage`` (a number or a name), by default the last one (a
    triaxial test's shearing follows its saturation and consolidation).

    Returns:
        ``(column, rows of the stage, rows before it, what was read)``; where the file
        has no stage column, ``(None, body, [], None)`` (a ``stage`` asked for is refused).
    """
    keys = {name_key(n) for n in STAGE_NAMES}
    col = next((j for j, h in enumerate(header) if name_key(split_header(h)[0]) in keys), None)
    if col is None:
        if stage is not None:
            fail(where, f"stage = {stage!r}, but no column of the header numbers stages ({', '.join(STAGE_NAMES)})")
        return None, body, [], None
    order = []
    for _, row in body:
        v = _stage_value(row[col], decimal_comma) if col < len(row) else ""
        if v not in order:
            order.append(v)
    want = order[-1] if stage is None else _stage_value(str(stage), False)
    shown = [f"{v:g}" if isinstance(v, float) else str(v) for v in order]
    if want not in order:
        fail(where, f"stage = {stage!r}: column {header[col]!r} holds stages {', '.join(shown)}")
    at = next(i for i, (_, row) in enumerate(body) if _stage_value(row[col], decimal_comma) == want)
    rows = [(k, r) for k, r in body if _stage_value(r[col], decimal_comma) == want]
    said = (f"stage {shown[order.index(want)]} of {', '.join(shown)}"
            + (" (the last; stage = N reads another)" if stage is None and len(order) > 1 else ""))
    return col, rows, body[:at], said
