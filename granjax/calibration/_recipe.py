"""Calibration recipes (``granjax calibrate RECIPE.toml``): the TOML schema, read and checked
once into frozen objects: a :class:`Recipe` holding the law and its start values, the
fit's :class:`~granjax.calibration._settings.FitSettings` (``[fit]`` and ``[weights]``),
the :class:`DataBlock` s of ``[[data]]`` and ``[[validate]]`` with the tests read from
them, and the :class:`Comparison` (``[compare]``). A change (the command line's
``--compare``, ``--cross-kind``) is a new object, never an edit.

Config schema (TOML; see ``docs/calibration.md``)::

    [law]                     # as in programs: name, nu, stiffness; params = start values
    name = "evesque"
    [fit]                     # free, method ("lm" | "adam"), starts, seed, n_points, max_iter,
                              # start ("data": free parameters not in [law.params] estimated
                              # from the fitted tests, the default; "defaults": the law's)
    free = ["M", "E_ref", "n", "Gamma", "lam", "k_p"]
    [fit.bounds]              # name = [lo, hi]
    [weights.quantity]        # q, epsv, p, e
    [weights.test]            # test id = weight
    [weights.kind]            # drained, undrained, oedometric = weight (a joint fit)
    [[data]]                  # fitted: format = "kfs" (a file or a folder) or "csv"
    [[validate]]              # predicted with the fitted parameters and scored, never fitted
    [compare]
    law = "mcc"               # the same fit with another law, side by side ("none": skip),
                              # or a list: ["mcc", "hypoplastic"], each fitted from its own start
    free = []                 # optional, one law: refit only these (none: predict with [law.params])
    cross_kind = false        # top level: run the cross-kind protocol (granjax calibrate --cross-kind)
    [uncertainty]
    method = "laplace"        # "none" (the default), "laplace" or "nuts": bands on every test, coverage
    samples = 200             # (granjax calibrate --uncertainty laplace|nuts); nuts: chains, warmup, draws,
                              # seconds (a time budget)

``[law] params_from = "report/fit.json"`` takes start values from an earlier fit's report
(explicit ``[law.params]`` win): a two-step calibration, e.g. ``calibration/kfs_induced.toml``.

Paths are relative to the config file; ``${GRANJAX_KFS_DIR}`` expands to the environment
variable (default ``../shared/data/kfs``, relative to the working directory).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from .._status import ConfigError
from ._kinds import KINDS
from ._settings import FitSettings
from ._labdata import E_RANGE, KFS_DEFAULT, check_e_range, read_csv_tests, read_kfs, read_kfs_dir, read_meta

#: The source checkout's calibration recipes (absent in a wheel install: only ever read).
CALIBRATION_DIR = Path(__file__).resolve().parents[2] / "calibration"



def _expand(path: str, base: Path) -> Path:
    def env(m):
        name = m.group(1)
        return os.environ.get(name, KFS_DEFAULT if name == "GRANJAX_KFS_DIR" else "")

    text = re.sub(r"\$\{(\w+)\}", env, path)
    p = Path(text)
    if text.startswith(("../shared", "./")) or p.is_absolute():
        return p if p.is_absolute() or p.exists() else base / p
    return base / p


#: The keys of a ``[[data]]`` / ``[[validate]]`` table, per format (the CSV reader's
#: options, :func:`~granjax.read_csv_tests`, beside the common ones).
BLOCK_KEYS = {"kfs": ("format", "path", "tests", "kinds", "e_range"),
              "csv": ("format", "path", "tests", "kind", "columns", "units", "sign", "strain", "test_id", "p0", "e0",
                      "e_range", "specimen", "stage")}


#: the names of text files read as CSV (any case: ``TEST1.CSV``; a spreadsheet's text
#: export is ``.txt``, tab-delimited); a KFS file is ``.dat``, a KFS folder has no suffix
CSV_SUFFIXES = (".csv", ".txt", ".tsv")
#: spreadsheet workbooks, which granjax does not read (exported as CSV, they are)
WORKBOOK_SUFFIXES = (".xlsx", ".xlsm", ".xls", ".ods", ".numbers")


def format_of(path, where="data") -> str:
    """A data file's format from its name: ``"csv"`` for :data:`CSV_SUFFIXES` (any case),
    ``"kfs"`` otherwise (a ``.dat`` file, a folder); a spreadsheet workbook is refused,
    saying how to export it."""
    suffix = Path(str(path)).suffix.lower()
    if suffix in WORKBOOK_SUFFIXES:
        raise ConfigError(f"{where}: {str(path)!r} is a spreadsheet workbook, which granjax does not read: save each "
                          "test's sheet as CSV (UTF-8), a header line of column names above the numbers, and give "
                          "those files")
    return "csv" if suffix in CSV_SUFFIXES else "kfs"


@dataclass(frozen=True)
class DataBlock:
    """One ``[[data]]`` or ``[[validate]]`` table: where its tests are and how they are
    read, checked when parsed (:func:`parse_block`); :meth:`read` reads them.

    Attributes:
        path: the KFS file or folder, or the CSV file (expanded, absolute or relative to
            the working directory).
        format: ``"kfs"`` or ``"csv"``.
        tests: the test ids to read (``None``: all); the others are never read.
        kinds: a KFS folder's kinds to read.
        e_range: the plausible void ratios.
        reading: the CSV reader's options (``kind``, ``columns``, ``units``, ``sign``,
            ``strain``, ``test_id``, ``p0``, ``e0``, ``specimen``, ``stage``; :func:`~granjax.read_csv_tests`).
        where: the table's place in the recipe (``data[0]``), which errors name.
    """

    path: Path
    format: str = "kfs"
    tests: tuple[str, ...] | None = None
    kinds: tuple[str, ...] = KINDS
    e_range: tuple[float, float] = E_RANGE
    reading: dict = field(default_factory=dict)
    where: str = "data"

    def read(self) -> list:
        """The block's :class:`LabTest` s, each read and checked by its reader."""
        w, path, only = self.where, self.path, self.tests
        if self.format == "kfs":
            if path.is_dir():
                got = read_kfs_dir(path, kinds=self.kinds, e_range=self.e_range, only=only)
            else:
                meta_path = path.parent.parent / "tests_meta.csv"
                got = [read_kfs(path, meta=read_meta(meta_path) if meta_path.exists() else None, e_range=self.e_range)]
        else:
            r = self.reading
            got = read_csv_tests(path, r.get("kind", "auto"), columns=r.get("columns"), units=r.get("units"),
                                 sign=r.get("sign", 1.0), strain=r.get("strain", "logarithmic"),
                                 test_id=r.get("test_id"), p0=r.get("p0"), e0=r.get("e0"), e_range=self.e_range,
                                 only=only, specimen=r.get("specimen"),
                                 stage=r.get("stage"))
        if only is not None:  # (the readers read only these; a single KFS file is checked here)
            missing = set(only) - {t.id for t in got}
            if missing:
                raise ConfigError(f"{w}.tests: {', '.join(sorted(missing))} not found in {path}")
            got = [t for t in got if t.id in only]
        return got


def parse_block(spec, base: Path, where="data[0]") -> DataBlock:
    """A ``[[data]]`` / ``[[validate]]`` table as a :class:`DataBlock` (paths relative to
    ``base``); an error names the table and the key."""
    if not isinstance(spec, dict) or "path" not in spec:
        raise ConfigError(f"{where}: expected a table with 'path'")
    fmt = spec.get("format") or format_of(spec["path"], f"{where}.path")
    if fmt not in BLOCK_KEYS:
        raise ConfigError(f"{where}.format = {fmt!r}: use {' or '.join(repr(f) for f in BLOCK_KEYS)}")
    unknown = set(spec) - set(BLOCK_KEYS[fmt])
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(unknown))} for format {fmt!r}")
    only = spec.get("tests")
    if only is not None and (not isinstance(only, list) or not all(isinstance(t, str) for t in only)):
        raise ConfigError(f"{where}.tests = {only!r}: expected a list of test ids")
    kinds = spec.get("kinds", list(KINDS))
    if not isinstance(kinds, list) or not all(k in KINDS for k in kinds):
        raise ConfigError(f"{where}.kinds = {kinds!r}: expected a list of {', '.join(KINDS)}")
    reading = {k: v for k, v in spec.items() if k not in ("format", "path", "tests", "kinds", "e_range")}
    return DataBlock(path=_expand(str(spec["path"]), base), format=fmt,
                     tests=None if only is None else tuple(only), kinds=tuple(kinds),
                     e_range=check_e_range(spec.get("e_range", E_RANGE), f"{where}.e_range"), reading=reading,
                     where=where)


def parse_blocks(specs, base: Path, where="data") -> tuple:
    """The ``[[data]]`` / ``[[validate]]`` tables as :class:`DataBlock` s."""
    if not isinstance(specs, list):
        raise ConfigError(f"{where}: expected [[{where}]] tables, got {specs!r}")
    return tuple(parse_block(spec, base, f"{where}[{i}]") for i, spec in enumerate(specs))


def load_tests(specs, base: Path, where="data"):
    """Read the ``[[data]]`` / ``[[validate]]`` tables into LabTests."""
    return [t for block in parse_blocks(specs, base, where) for t in block.read()]


@dataclass(frozen=True)
class Comparison:
    """The recipe's ``[compare]``: laws fitted (or predicted) beside the main one.

    Attributes:
        laws: the comparison laws' names (none: no comparison).
        free: with one law, refit only these (``()``: predict it with the main law's
            shared parameters); ``None``: each law fitted from its own start.
    """

    laws: tuple[str, ...] = ("mcc",)
    free: tuple[str, ...] | None = None


@dataclass(frozen=True)
class Recipe:
    """A calibration recipe, read and checked once (:func:`load_recipe`,
    :func:`parse_recipe`); a change is a new one (``dataclasses.replace``).

    Attributes:
        law: the law fitted.
        params: its start values (defaults, ``[law.params]``, an earlier fit's,
            estimates from the data).
        start_from: ``{free name: where its start value came from}``.
        fit: how the fit searches and weighs (:class:`FitSettings`).
        data: the fitted tests (``[[data]]``).
        validate: the tests predicted and scored, never fitted (``[[validate]]``).
        compare: the comparison laws (:class:`Comparison`).
        cross_kind: run the cross-kind protocol.
        source: where the recipe came from (a path, ``"<command line>"``).
        title: its title.
        true: the parameters that made synthetic data (the demo's), shown beside the fit.
        data_blocks: the ``[[data]]`` tables the fitted tests were read from
            (:class:`DataBlock`).
        validate_blocks: the ``[[validate]]`` tables likewise.
    """

    law: object
    params: dict
    start_from: dict
    fit: FitSettings
    data: tuple
    validate: tuple = ()
    compare: Comparison = Comparison()
    cross_kind: bool = False
    source: str = "<dict>"
    title: str = ""
    true: dict | None = None
    data_blocks: tuple = ()
    validate_blocks: tuple = ()

    def settings_json(self) -> dict:
        """What ``fit.json`` stores under ``settings``: the fit's settings, the source,
        the title, each free parameter's start and its origin, the true values if any."""
        doc = dict(self.fit.as_json(), free=list(self.free), source=self.source, title=self.title)
        doc["start"] = {k: {"value": float(self.params[k]), "from": where} for k, where in self.start_from.items()}
        if self.true:
            doc["true"] = dict(self.true)
        return doc

    @property
    def free(self) -> tuple:
        """The free parameters (the fit's, or the law's default set)."""
        return self.fit.free if self.fit.free is not None else tuple(self.law.default_free())


def load_recipe(path) -> Recipe:
    """Read a calibration recipe (TOML)."""
    from ..driver import read_toml

    path = Path(path)
    return parse_recipe(read_toml(path, "calibration config"), base=path.parent, source=str(path))


def _fit_settings(fit_spec, weights, law, uncertainty=None) -> FitSettings:
    """``[fit]``, ``[weights]`` and ``[uncertainty]`` as :class:`FitSettings`; an error names
    the recipe's field."""
    allowed = {"free", "method", "starts", "seed", "n_points", "max_iter", "bounds", "start"}
    bad = set(fit_spec) - allowed
    if bad:
        raise ConfigError(f"fit: unknown key(s) {', '.join(sorted(bad))} (allowed: {', '.join(sorted(allowed))})")
    free = fit_spec.get("free", list(law.default_free()))
    if not isinstance(free, (list, tuple)) or not all(isinstance(k, str) for k in free):
        raise ConfigError(f"fit.free = {free!r}: expected a list of parameter names")
    for k in free:
        if k not in law.parameter_names():
            raise ConfigError(f"fit.free: {k!r} is not a parameter of law {law.name!r} ({', '.join(law.parameter_names())})")
    if not isinstance(weights, dict):
        raise ConfigError(f"weights: expected a table, got {weights!r}")
    for table in weights:
        if table not in WEIGHT_TABLES:
            raise ConfigError(f"weights.{table}: unknown table (allowed: {', '.join(WEIGHT_TABLES)})")
    fields = {k: v for k, v in fit_spec.items() if k != "start"}
    fields.update({f"{table}_weights": entries for table, entries in weights.items()})
    uncertainty = {} if uncertainty is None else uncertainty
    keys = ("samples", "chains", "warmup", "draws", "seconds")
    if not isinstance(uncertainty, dict) or set(uncertainty) - {"method", *keys}:
        raise ConfigError(f"uncertainty = {uncertainty!r}: expected a table with method (and samples, chains, "
                          "warmup, draws, seconds)")
    fields.update({k: v for k, v in (("uncertainty", uncertainty.get("method")),
                                     *((key, uncertainty.get(key)) for key in keys))
                   if v is not None})
    try:
        return FitSettings(**dict(fields, free=tuple(free)))
    except ValueError as exc:  # the settings' field names are the recipe's, under their tables
        msg = str(exc)
        table = next((t for t in WEIGHT_TABLES if msg.startswith(f"{t}_weights")), None)
        if table:
            where = f"weights.{table}{msg[len(table) + len('_weights'):]}"
        elif msg.startswith(("uncertainty", *keys)):
            where = "uncertainty." + ("method" + msg[len("uncertainty"):] if msg.startswith("unc") else msg)
        else:
            where = f"fit.{msg}"
        raise ConfigError(where) from exc


def parse_recipe(doc, base=Path("."), source="<dict>") -> Recipe:
    """A recipe from its TOML document ``doc`` (paths relative to ``base``)."""
    from ..driver import parse_law

    unknown = set(doc) - {"title", "law", "fit", "weights", "data", "validate", "compare", "output", "cross_kind",
                          "uncertainty"}
    if unknown:
        raise ConfigError(f"{source}: unknown top-level key(s) {', '.join(sorted(unknown))}")
    if "law" not in doc:
        raise ConfigError(f"{source}: missing [law]")
    law_spec, earlier = doc["law"], None
    if isinstance(law_spec, dict):  # parse_law reports anything else
        law_spec = dict(law_spec)
        earlier = law_spec.pop("params_from", None)
    law, params = parse_law(law_spec)
    origin = {k: "recipe ([law.params])" for k in law_spec.get("params", {})} if isinstance(law_spec, dict) else {}
    if earlier is not None:
        given = law_spec.get("params", {})
        taken = {k: v for k, v in read_fit_parameters(_expand(str(earlier), base), "law.params_from").items()
                 if k in law.parameter_names() and k not in given}
        params.update(taken)
        origin.update({k: f"an earlier fit ({earlier})" for k in taken})
        try:
            law.check_param_values(params)
        except ValueError as exc:
            raise ConfigError(f"law.params_from = {earlier!r}: {exc}") from exc
    fit_spec = doc.get("fit", {})
    if not isinstance(fit_spec, dict):
        raise ConfigError(f"fit: expected a table, got {fit_spec!r}")
    settings = _fit_settings(fit_spec, doc.get("weights", {}), law, doc.get("uncertainty"))
    if "data" not in doc or not doc["data"]:
        raise ConfigError(f"{source}: no [[data]] to fit")
    blocks = {role: parse_blocks(doc.get(role, []), base, role) for role in ("data", "validate")}
    data, validate = ([t for b in blocks[role] for t in b.read()] for role in ("data", "validate"))
    start_rule = fit_spec.get("start", "data")
    if start_rule not in ("data", "defaults"):
        raise ConfigError(f"fit.start = {start_rule!r}: use 'data' (estimates from the fitted tests) or 'defaults'")
    start = start_values(law, params, settings.free, settings.bounds, data if start_rule == "data" else (), origin)
    cross = doc.get("cross_kind", False)
    if not isinstance(cross, bool):
        raise ConfigError(f"cross_kind = {cross!r}: expected true or false")
    return Recipe(law=law, params=start["params"], start_from=start["from"], fit=settings, data=tuple(data),
                  validate=tuple(validate), compare=parse_comparison(doc.get("compare", {})), cross_kind=cross,
                  source=source, title=doc.get("title", ""), data_blocks=blocks["data"],
                  validate_blocks=blocks["validate"])


def parse_comparison(compare_spec, where="compare") -> Comparison:
    """``[compare]`` as a :class:`Comparison`, each law's name and free set checked
    (``where``: the field an error names)."""
    from ..laws import make_law

    if not isinstance(compare_spec, dict):
        raise ConfigError(f"{where}: expected a table, got {compare_spec!r}")
    bad = set(compare_spec) - {"law", "free"}
    if bad:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(bad))} (allowed: free, law)")
    compare = compare_spec.get("law", "mcc")
    if isinstance(compare, str):
        compare = [] if compare == "none" else [compare]
    if not isinstance(compare, list) or not all(isinstance(c, str) and c != "none" for c in compare):
        raise ConfigError(f"{where}.law = {compare_spec.get('law')!r}: expected a law's name, a list of names, "
                          "or 'none'")
    for name in compare:
        try:
            make_law(name)
        except ConfigError as exc:
            raise ConfigError(f"{where}.law: {exc}") from exc
    compare_free = compare_spec.get("free")
    if compare_free is not None:
        if not isinstance(compare_free, list) or not all(isinstance(k, str) for k in compare_free):
            raise ConfigError(f"{where}.free = {compare_free!r}: expected a list of parameter names")
        if len(compare) != 1:
            raise ConfigError(f"{where}.free: given for {len(compare)} comparison laws ({', '.join(compare) or 'none'});"
                              " it applies to one (each law of a list is fitted from its own start)")
        names = make_law(compare[0]).parameter_names()
        unknown = [k for k in compare_free if k not in names]
        if unknown:
            raise ConfigError(f"{where}.free: {unknown} not parameters of law {compare[0]!r} ({', '.join(names)})")
        compare_free = tuple(compare_free)
    return Comparison(laws=tuple(compare), free=compare_free)


def start_values(law, params, free, bounds, tests, origin):
    """The fit's start: ``params`` (defaults, the recipe's, an earlier fit's), and for each
    free parameter that none of them set, the estimate from the fitted ``tests``
    (:func:`~granjax.calibration._start.data_start`) where the data give one.

    Returns:
        ``{"params": the start, "from": {free name: where its start came from}}``.
    """
    from ._space import fit_bounds
    from ._start import data_start

    open_ = [k for k in free if k not in origin]
    found = data_start(law, tests, open_, fit_bounds(law, bounds)) if tests else {}
    try:  # the estimates one by one are admissible; together they must satisfy the law's constraints too
        law.check_param_values(dict(params, **{k: e.value for k, e in found.items()}))
    except ValueError:
        found = {}
    params = dict(params, **{k: e.value for k, e in found.items()})
    where = {k: origin[k] if k in origin else f"data: {found[k].source}" if k in found else "the law's default"
             for k in free}
    return {"params": params, "from": where}


def read_fit_parameters(path, field="params_from"):
    """All parameters (fitted and fixed) of a ``fit.json`` that ``granjax calibrate`` wrote."""
    import json

    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{field} = '{path}': no such file (run the calibration that writes it first)")
    try:
        doc = json.loads(path.read_text())
        out = {k: float(v) for k, v in doc.get("fixed", {}).items()}
        out.update({k: float(v["value"]) for k, v in doc["parameters"].items()})
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ConfigError(f"{field} = '{path}': not a granjax fit.json ({exc})") from exc
    return out


#: The recipe's ``[weights]`` tables (each a :class:`FitSettings` field ``<table>_weights``).
WEIGHT_TABLES = ("test", "quantity", "kind")
