"""Calibration recipes (``granjax calibrate CONFIG.toml``): the TOML schema, read and checked.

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

``[law] params_from = "report/fit.json"`` takes start values from an earlier fit's report
(explicit ``[law.params]`` win): a two-step calibration, e.g. ``calibration/kfs_induced.toml``.

Paths are relative to the config file; ``${GRANJAX_KFS_DIR}`` expands to the environment
variable (default ``../shared/data/kfs``, relative to the working directory).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from .._status import ConfigError
from ._kinds import COMPARED_QUANTITIES, KINDS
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


def load_tests(specs, base: Path, where="data"):
    """Read the ``[[data]]`` / ``[[validate]]`` tables into LabTests."""
    tests = []
    for i, spec in enumerate(specs):
        w = f"{where}[{i}]"
        if not isinstance(spec, dict) or "path" not in spec:
            raise ConfigError(f"{w}: expected a table with 'path'")
        fmt = spec.get("format", "kfs")
        path = _expand(str(spec["path"]), base)
        only = spec.get("tests")
        kinds = spec.get("kinds", list(KINDS))
        e_range = check_e_range(spec.get("e_range", E_RANGE), f"{w}.e_range")
        if fmt == "kfs":
            unknown = set(spec) - {"format", "path", "tests", "kinds", "e_range"}
            if unknown:
                raise ConfigError(f"{w}: unknown key(s) {', '.join(sorted(unknown))} for format 'kfs'")
            if path.is_dir():
                got = read_kfs_dir(path, kinds=kinds, e_range=e_range, only=only)
            else:
                meta_path = path.parent.parent / "tests_meta.csv"
                got = [read_kfs(path, meta=read_meta(meta_path) if meta_path.exists() else None, e_range=e_range)]
        elif fmt == "csv":
            allowed = {"format", "path", "tests", "kind", "columns", "units", "sign", "strain", "test_id", "p0", "e0",
                       "e_range"}
            unknown = set(spec) - allowed
            if unknown:
                raise ConfigError(f"{w}: unknown key(s) {', '.join(sorted(unknown))} for format 'csv'")
            got = read_csv_tests(path, spec.get("kind", "auto"), columns=spec.get("columns"), units=spec.get("units"),
                                 sign=float(spec.get("sign", 1.0)), strain=spec.get("strain", "logarithmic"),
                                 test_id=spec.get("test_id"), p0=spec.get("p0"), e0=spec.get("e0"), e_range=e_range,
                                 only=only)
        else:
            raise ConfigError(f"{w}.format = {fmt!r}: use 'kfs' or 'csv'")
        if only is not None:  # (the readers read only these; a single KFS file is checked here)
            missing = set(only) - {t.id for t in got}
            if missing:
                raise ConfigError(f"{w}.tests: {', '.join(sorted(missing))} not found in {path}")
            got = [t for t in got if t.id in only]
        tests += got
    return tests


def load_config(path):
    """Read a calibration config (TOML)."""
    from ..driver._program_toml import read_toml

    path = Path(path)
    return parse_config(read_toml(path, "calibration config"), base=path.parent, source=str(path))


def parse_config(doc, base=Path("."), source="<dict>"):
    from ..driver._program_toml import parse_law

    unknown = set(doc) - {"title", "law", "fit", "weights", "data", "validate", "compare", "output", "cross_kind"}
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
    fit_spec = dict(doc.get("fit", {}))
    allowed = {"free", "method", "starts", "seed", "n_points", "max_iter", "bounds", "start"}
    bad = set(fit_spec) - allowed
    if bad:
        raise ConfigError(f"fit: unknown key(s) {', '.join(sorted(bad))} (allowed: {', '.join(sorted(allowed))})")
    free = fit_spec.get("free", list(law.default_free()))
    for k in free:
        if k not in law.parameter_names():
            raise ConfigError(f"fit.free: {k!r} is not a parameter of law {law.name!r} ({', '.join(law.parameter_names())})")
    bounds = {}
    for k, b in fit_spec.get("bounds", {}).items():
        if not (isinstance(b, list) and len(b) == 2 and b[0] < b[1]):
            raise ConfigError(f"fit.bounds.{k} = {b!r}: expected [lo, hi] with lo < hi")
        bounds[k] = (float(b[0]), float(b[1]))
    if fit_spec.get("method", "lm") not in ("lm", "adam"):
        raise ConfigError(f"fit.method = {fit_spec['method']!r}: use 'lm' or 'adam'")
    weights = doc.get("weights", {})
    _check_weights(weights)
    if "data" not in doc or not doc["data"]:
        raise ConfigError(f"{source}: no [[data]] to fit")
    data = load_tests(doc["data"], base, "data")
    validate = load_tests(doc.get("validate", []), base, "validate")
    start_rule = fit_spec.get("start", "data")
    if start_rule not in ("data", "defaults"):
        raise ConfigError(f"fit.start = {start_rule!r}: use 'data' (estimates from the fitted tests) or 'defaults'")
    start = start_values(law, params, free, bounds, data if start_rule == "data" else (), origin)
    compare_spec = doc.get("compare", {})
    bad = set(compare_spec) - {"law", "free"}
    if bad:
        raise ConfigError(f"compare: unknown key(s) {', '.join(sorted(bad))} (allowed: free, law)")
    compare = compare_spec.get("law", "mcc")
    if isinstance(compare, str):
        compare = [] if compare == "none" else [compare]
    if not isinstance(compare, list) or not all(isinstance(c, str) and c != "none" for c in compare):
        raise ConfigError(f"compare.law = {compare_spec.get('law')!r}: expected a law's name, a list of names, "
                          "or 'none'")
    from ..laws._registry import make_law

    for name in compare:
        try:
            make_law(name)
        except ConfigError as exc:
            raise ConfigError(f"compare.law: {exc}") from exc
    compare_free = compare_spec.get("free")
    if compare_free is not None:
        if not isinstance(compare_free, list) or not all(isinstance(k, str) for k in compare_free):
            raise ConfigError(f"compare.free = {compare_free!r}: expected a list of parameter names")
        if len(compare) != 1:
            raise ConfigError(f"compare.free: given for {len(compare)} comparison laws ({', '.join(compare) or 'none'});"
                              " it applies to one (each law of a list is fitted from its own start)")
        names = make_law(compare[0]).parameter_names()
        unknown = [k for k in compare_free if k not in names]
        if unknown:
            raise ConfigError(f"compare.free: {unknown} not parameters of law {compare[0]!r} ({', '.join(names)})")
    cross = doc.get("cross_kind", False)
    if not isinstance(cross, bool):
        raise ConfigError(f"cross_kind = {cross!r}: expected true or false")
    return dict(law=law, params=start["params"], start=start["from"], free=tuple(free), bounds=bounds, method=fit_spec.get("method", "lm"),
                starts=int(fit_spec.get("starts", 1)), seed=int(fit_spec.get("seed", 0)),
                n_points=int(fit_spec.get("n_points", 40)), max_iter=int(fit_spec.get("max_iter", 60)),
                test_weights=dict(weights.get("test", {})), quantity_weights=dict(weights.get("quantity", {})),
                kind_weights=dict(weights.get("kind", {})),
                data=data, validate=validate, compare=compare, compare_free=compare_free, cross_kind=cross, source=source,
                title=doc.get("title", ""))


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


WEIGHT_TABLES = {"test": None, "quantity": COMPARED_QUANTITIES, "kind": KINDS}


def _check_weights(weights):
    """``[weights.test|quantity|kind]``: tables of non-negative numbers with known keys."""
    if not isinstance(weights, dict):
        raise ConfigError(f"weights: expected a table, got {weights!r}")
    for table, entries in weights.items():
        if table not in WEIGHT_TABLES:
            raise ConfigError(f"weights.{table}: unknown table (allowed: {', '.join(WEIGHT_TABLES)})")
        if not isinstance(entries, dict):
            raise ConfigError(f"weights.{table}: expected a table of weights, got {entries!r}")
        allowed = WEIGHT_TABLES[table]
        for k, w in entries.items():
            if allowed is not None and k not in allowed:
                raise ConfigError(f"weights.{table}.{k}: unknown key (allowed: {', '.join(allowed)})")
            if isinstance(w, bool) or not isinstance(w, (int, float)) or not (w >= 0) or w == float("inf"):
                raise ConfigError(f"weights.{table}.{k} = {w!r}: expected a finite number >= 0")
