"""``granjax calibrate``: configs, the embedded demo, and the job itself (SPEC §6-7).

Config schema (TOML; see ``docs/calibration.md``)::

    [law]                     # as in programs: name, nu, stiffness; params = start values
    name = "evesque"
    [fit]                     # free, method ("lm" | "adam"), starts, seed, n_points, max_iter
    free = ["M", "E_ref", "n", "Gamma", "lam", "k_p"]
    [fit.bounds]              # name = [lo, hi]
    [weights.quantity]        # q, epsv, p, e
    [weights.test]            # test id = weight
    [weights.kind]            # drained, undrained, oedometric = weight (a joint fit)
    [[data]]                  # fitted: format = "kfs" (a file or a folder) or "csv"
    [[validate]]              # predicted with the fitted parameters and scored, never fitted
    [compare]
    law = "mcc"               # the same fit with another law, side by side ("none": skip)
    free = []                 # optional: refit only these (none: predict with [law.params])

``[law] params_from = "report/fit.json"`` takes start values from an earlier fit's report
(explicit ``[law.params]`` win): a two-step calibration, e.g. ``calibration/kfs_induced.toml``.

Paths are relative to the config file; ``${GRANJAX_KFS_DIR}`` expands to the environment
variable (default ``../shared/data/kfs``, relative to the working directory).
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path

import numpy as np

from ._fit import COMPARED, fit, prediction
from ..laws._parameters import same_meaning
from ._labdata import E_RANGE, KINDS, DataWarning, check_e_range, read_csv_tests, read_kfs, read_kfs_dir, read_meta
from .._status import ConfigError

KFS_DEFAULT = "../shared/data/kfs"
#: The source checkout's calibration recipes (absent in a wheel install: only ever read).
CALIBRATION_DIR = Path(__file__).resolve().parents[2] / "calibration"
#: Where a wheel carries the demo data (``calibration/demo`` at build time, see pyproject.toml).
SHIPPED_DEMO = Path(__file__).resolve().parents[1] / "_demo"

# The documented parameters of the demo data (calibration/demo/README.md).
DEMO_TRUE = {"M": 2.3, "E_ref": 25_000.0, "n": 0.8, "Gamma": 1.97, "lam": 0.032, "k_p": 3.3}
DEMO_DRAINED = [(50.0, 0.95), (100.0, 0.96), (200.0, 0.93), (50.0, 0.78), (100.0, 0.76), (200.0, 0.74)]
DEMO_UNDRAINED = [(100.0, 0.80), (200.0, 0.76)]
DEMO_NOISE = 0.01  # 1 % of each test's largest |q|; 1 % of the largest epsv range


def kfs_dir():
    return Path(os.environ.get("GRANJAX_KFS_DIR", KFS_DEFAULT))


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
                got = read_kfs_dir(path, kinds=kinds, e_range=e_range)
            else:
                meta_path = path.parent.parent / "tests_meta.csv"
                got = [read_kfs(path, meta=read_meta(meta_path) if meta_path.exists() else None, e_range=e_range)]
        elif fmt == "csv":
            allowed = {"format", "path", "tests", "kind", "columns", "units", "sign", "strain", "test_id", "p0", "e0",
                       "e_range"}
            unknown = set(spec) - allowed
            if unknown:
                raise ConfigError(f"{w}: unknown key(s) {', '.join(sorted(unknown))} for format 'csv'")
            if "kind" not in spec:
                raise ConfigError(f"{w}: format 'csv' needs kind = one of {', '.join(KINDS)}")
            got = read_csv_tests(path, spec["kind"], columns=spec.get("columns"), units=spec.get("units"),
                                 sign=float(spec.get("sign", 1.0)), strain=spec.get("strain", "logarithmic"),
                                 test_id=spec.get("test_id"), p0=spec.get("p0"), e0=spec.get("e0"), e_range=e_range)
        else:
            raise ConfigError(f"{w}.format = {fmt!r}: use 'kfs' or 'csv'")
        if only is not None:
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

    unknown = set(doc) - {"title", "law", "fit", "weights", "data", "validate", "compare", "output"}
    if unknown:
        raise ConfigError(f"{source}: unknown top-level key(s) {', '.join(sorted(unknown))}")
    if "law" not in doc:
        raise ConfigError(f"{source}: missing [law]")
    law_spec, earlier = doc["law"], None
    if isinstance(law_spec, dict):  # parse_law reports anything else
        law_spec = dict(law_spec)
        earlier = law_spec.pop("params_from", None)
    law, params = parse_law(law_spec)
    if earlier is not None:
        given = law_spec.get("params", {})
        params.update({k: v for k, v in read_fit_parameters(_expand(str(earlier), base), "law.params_from").items()
                       if k in law.parameter_names() and k not in given})
        try:
            law.check_param_values(params)
        except ValueError as exc:
            raise ConfigError(f"law.params_from = {earlier!r}: {exc}") from exc
    fit_spec = dict(doc.get("fit", {}))
    allowed = {"free", "method", "starts", "seed", "n_points", "max_iter", "bounds"}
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
    compare_spec = doc.get("compare", {})
    bad = set(compare_spec) - {"law", "free"}
    if bad:
        raise ConfigError(f"compare: unknown key(s) {', '.join(sorted(bad))} (allowed: free, law)")
    compare = compare_spec.get("law", "mcc")
    compare_free = compare_spec.get("free")
    if compare_free is not None:
        if not isinstance(compare_free, list) or not all(isinstance(k, str) for k in compare_free):
            raise ConfigError(f"compare.free = {compare_free!r}: expected a list of parameter names")
        from ..laws._registry import make_law

        names = make_law(compare).parameter_names() if compare != "none" else ()
        unknown = [k for k in compare_free if k not in names]
        if unknown:
            raise ConfigError(f"compare.free: {unknown} not parameters of law {compare!r} ({', '.join(names)})")
    return dict(law=law, params=params, free=tuple(free), bounds=bounds, method=fit_spec.get("method", "lm"),
                starts=int(fit_spec.get("starts", 1)), seed=int(fit_spec.get("seed", 0)),
                n_points=int(fit_spec.get("n_points", 40)), max_iter=int(fit_spec.get("max_iter", 60)),
                test_weights=dict(weights.get("test", {})), quantity_weights=dict(weights.get("quantity", {})),
                kind_weights=dict(weights.get("kind", {})),
                data=data, validate=validate, compare=compare, compare_free=compare_free, source=source,
                title=doc.get("title", ""))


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


def _compare_fit(name, tests, cfg, log):
    from ..laws._camclay import CamClay
    from ..laws._registry import make_law

    law = make_law(name)
    if cfg.get("compare_free") is not None:
        # only compare.free refitted (none: a prediction)
        start = comparison_start(cfg["law"], cfg["params"], law)
        if not cfg["compare_free"]:
            if log:
                log(f"side-by-side prediction with {name} (nothing refitted)")
            return prediction(law, start, tests, cfg["n_points"], cfg["test_weights"], cfg["quantity_weights"],
                              kind_weights=cfg["kind_weights"])
        if log:
            log(f"side-by-side fit with {name} ({', '.join(cfg['compare_free'])} free):")
        return fit(law, tests, free=tuple(cfg["compare_free"]), start=start, n_points=cfg["n_points"], method="lm",
                   max_iter=min(cfg["max_iter"], 20), weights=cfg["test_weights"],
                   quantity_weights=cfg["quantity_weights"], kind_weights=cfg["kind_weights"], log=log)
    start = dict(law.default_params())
    if isinstance(law, CamClay):
        start = camclay_start(tests, start)
    if log:
        log(f"side-by-side fit with {name} (its own start, run to convergence):")
    return fit(law, tests, start=start, n_points=cfg["n_points"], method="lm", max_iter=max(cfg["max_iter"], 60),
               weights=cfg["test_weights"], quantity_weights=cfg["quantity_weights"], kind_weights=cfg["kind_weights"],
               log=log)


WEIGHT_TABLES = {"test": None, "quantity": tuple(dict.fromkeys(q for qs in COMPARED.values() for q in qs)),
                 "kind": tuple(COMPARED)}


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


def comparison_start(main_law, params, law):
    """Start of the comparison ``law`` from the main law's ``params``: the parameters that
    mean the same in both (:func:`~granjax._parameters.same_meaning`: the critical state
    line's ``Gamma``, ``lam``, ``p_ref``; Rowe's ``M`` is not Cam-clay's), the comparison
    law's defaults for the rest."""
    main, mine = main_law.parameter_table(), law.parameter_table()
    return dict(law.default_params(), **{k: v for k, v in params.items() if same_meaning(main.get(k), mine.get(k))})


def camclay_start(tests, start):
    """Cam-clay's start for a sand: the defaults, with ``Gamma`` raised where needed so
    that every sample starts inside its yield surface.

    Starts from the data were tried on KFS and are worse: ``M`` from the drained tests'
    end ratio ``q/p`` (1.41) stalls LM at a loss of 733 (the default ``M = 1.2`` reaches
    1.6 in 20 steps), and a sand's ``lam`` from the end states (0.03) makes the dense
    samples' ``p_c`` (exponential in ``1/(lam - kappa)``) overflow (loss ~1e9)."""
    out = dict(start)
    need = max(1.0 + t.e0 + out["lam"] * np.log(t.p0 / out["p_ref"]) for t in tests) + 0.05
    out["Gamma"] = max(out["Gamma"], float(need))
    return out


PROGRESS = "progress.json"


def _progress_key(cfg, fitted):
    """What a checkpoint must match to be resumed: the law, the free set, the fitted tests."""
    return {"law": cfg["law"].name, "free": list(cfg["free"]), "tests": [t.id for t in fitted]}


def read_progress(out, cfg, fitted):
    """The checkpoint of an interrupted calibration in ``out`` (``--resume``), checked
    against the config; None if there is none."""
    import json

    path = Path(out) / PROGRESS
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
        key, params, history = doc["key"], dict(doc["params"]), list(doc["history"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"--resume: {path} is not a granjax checkpoint ({exc})") from exc
    want = _progress_key(cfg, fitted)
    if key != want:
        diff = ", ".join(f"{k}: {key.get(k)!r} there, {v!r} here" for k, v in want.items() if key.get(k) != v)
        raise ConfigError(f"--resume: {path} belongs to another calibration ({diff}); use another -o or drop --resume")
    return {"params": params, "history": history, "loss": float(doc["loss"]), "finished": bool(doc.get("finished"))}


def run(cfg, out, log=print, resume=False):
    """Fit, compare, write the report to ``out``. Every accepted step of the main fit is
    checkpointed to ``out/progress.json`` (best parameters, loss history); a run that
    is interrupted (Ctrl-C, a kill) keeps it, and ``resume=True`` starts from it."""
    from .._io import write_json
    from ._report import write_report

    fitted = [t for t in cfg["data"]]
    out = Path(out)
    start, earlier = dict(cfg["params"]), []
    if resume:
        got = read_progress(out, cfg, fitted)
        if got is None:
            if log:
                log(f"--resume: no {PROGRESS} in {out}/; starting afresh")
        else:
            start.update({k: v for k, v in got["params"].items() if k in cfg["law"].parameter_names()})
            earlier = got["history"]
            if log:
                log(f"--resume: continuing from {out / PROGRESS} (loss {got['loss']:.6e} after "
                    f"{max(len(earlier) - 1, 0)} step(s))")
    key = _progress_key(cfg, fitted)

    best = [np.inf]

    def checkpoint(s, params, loss, history, finished=False):
        # the best point over every start so far (a later start's first steps may be worse)
        if finished or loss < best[0]:
            best[0] = min(best[0], loss)
            write_json({"key": key, "start": s, "params": params, "loss": loss, "history": earlier + history,
                        "finished": finished}, out / PROGRESS)

    if log:
        log(f"calibrating {cfg['law'].name} on {len(fitted)} test(s): {', '.join(t.id for t in fitted)}")
        log(f"free: {', '.join(cfg['free'])}; method {cfg['method']}, {cfg['starts']} start(s), seed {cfg['seed']}")
    res = fit(cfg["law"], fitted, free=cfg["free"], start=start, bounds=cfg["bounds"],
              n_points=cfg["n_points"], method=cfg["method"], starts=1 if earlier else cfg["starts"],
              seed=cfg["seed"], max_iter=cfg["max_iter"], weights=cfg["test_weights"],
              quantity_weights=cfg["quantity_weights"], kind_weights=cfg["kind_weights"], log=log, on_iter=checkpoint)
    if earlier:
        res.history = earlier + res.history[1:]
    checkpoint(0, {k: float(v) for k, v in res.params.items()}, res.loss, res.history[len(earlier):], finished=True)
    compare = None
    if cfg["compare"] and cfg["compare"] != "none":
        try:
            compare = _compare_fit(cfg["compare"], fitted, cfg, log)
        except Exception as exc:  # noqa: BLE001 - the comparison must not lose the main fit
            if log:
                log(f"  comparison fit with {cfg['compare']} failed: {exc}")
    settings = {k: cfg[k] for k in ("free", "method", "starts", "seed", "n_points", "max_iter",
                                    "test_weights", "quantity_weights", "kind_weights", "source", "title")}
    settings["bounds"] = {k: list(v) for k, v in cfg["bounds"].items()}
    doc = write_report(out, res, fitted, cfg["validate"], settings, compare=compare, log=None)
    if log:
        w = max(len(k) for k in res.free)
        log(f"\nfitted in {res.seconds:.1f} s (loss {res.loss:.4e}, {res.n_residuals} residuals):")
        conv = doc["convergence"]
        log(f"stopped: {conv['stop_reason']} ({conv['message']}) after {conv['iterations']} step(s); "
            f"|J^T r| = {conv['grad_norm']:.2e}, cond(J^T J) = {conv['cond_JtJ']:.2e}")
        for k in res.free:
            flag = "  (on a bound: standard error meaningless)" if k in conv["on_bound"] else ""
            log(f"  {k:<{w}} = {res.params[k]:12.6g} ± {res.se[k]:.2g}{flag}")
        for tid, d in doc["fit"].items():
            log(f"  {tid:>8}: " + ", ".join(f"R²({q}) = {v['R2']:.3f}" for q, v in d.items() if q != "status"))
        for tid, d in doc.get("validation", {}).items():
            log(f"  {tid:>8} (validation): " + ", ".join(f"R²({q}) = {v['R2']:.3f}, RMSE {v['RMSE']:.3g}"
                                                        for q, v in d.items() if q != "status"))
        if compare is not None:
            log(f"  {compare.law.name}: loss {compare.loss:.4e} (vs {res.loss:.4e}), stopped: {compare.stop_reason}")
        log(f"report -> {out}/report.html (and fit.json, summary.csv, summary.png, the figures)")
    return res, doc


# --- the embedded demo ------------------------------------------------------------------
def generate_demo(folder, seed=0):
    """Write the demo data set (generated by granjax from :data:`DEMO_TRUE`, with noise)."""
    from ..driver import _stage as st
    from ..driver._simulate import Options, check, initial_state, simulate
    from ..laws._evesque import EvesqueIsotropic

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    law = EvesqueIsotropic()
    P = dict(law.default_params(), **DEMO_TRUE)
    rng = np.random.default_rng(seed)
    opts = Options(rtol=1e-6, atol=1e-8, n_save=201)
    runs = []
    for i, (p0, e0) in enumerate(DEMO_DRAINED):
        prog = st.program(st.drained_triaxial(1e-3, "eps1 >= 0.25"))
        runs.append((f"D{i + 1}", "drained", check(simulate(law, P, prog, initial_state(p=p0, e=e0), opts)).columns()))
    for i, (p0, e0) in enumerate(DEMO_UNDRAINED):
        prog = st.program(st.undrained(1e-3, "eps1 >= 0.05"))
        runs.append((f"U{i + 1}", "undrained", check(simulate(law, P, prog, initial_state(p=p0, e=e0), opts)).columns()))
    ev_range = max(np.ptp(c["epsv"]) for _, k, c in runs if k == "drained")
    files = {"drained": [], "undrained": []}
    for tid, kind, c in runs:
        qn = c["q"] + DEMO_NOISE * np.max(np.abs(c["q"])) * rng.standard_normal(len(c["q"]))
        evn = c["epsv"] + (DEMO_NOISE * ev_range * rng.standard_normal(len(c["q"])) if kind == "drained" else 0.0)
        pn = c["p"] + (DEMO_NOISE * np.max(np.abs(c["p"])) * rng.standard_normal(len(c["q"])) if kind == "undrained" else 0.0)
        for j in range(len(c["t"])):
            noisy = [tid, c["eps1"][j], qn[j], pn[j] if kind == "undrained" else c["p"][j], evn[j], c["e"][j]]
            files[kind].append(noisy)
        # the first point is the measured initial state: keep it exact
        files[kind][-len(c["t"])][2:5] = [c["q"][0], c["p"][0], c["epsv"][0]]
    header = "test_id,eps1,q,p,epsv,e\n"
    for kind, data in files.items():
        with (folder / f"demo_{kind}.csv").open("w") as fh:
            fh.write(header)
            for r in data:
                fh.write(f"{r[0]},{float(r[1])!r},{float(r[2])!r},{float(r[3])!r},{float(r[4])!r},{float(r[5])!r}\n")
    return folder


def demo_dir():
    """The demo data folder: the one a wheel ships (``granjax/_demo``), else the source
    checkout's ``calibration/demo``; None if neither holds the data."""
    for folder in (SHIPPED_DEMO, CALIBRATION_DIR / "demo"):
        if (folder / "demo_drained.csv").is_file() and (folder / "demo_undrained.csv").is_file():
            return folder
    return None


def demo_config(folder=None, out=None):
    """The embedded default: fit the demo's drained tests, predict its undrained ones.

    ``folder``: the demo data (default :func:`demo_dir`). Where there is none, the data
    are generated into ``out/demo-data`` (the job's output folder; nothing is ever
    written next to the code)."""
    folder = Path(folder) if folder is not None else demo_dir()
    if folder is None:
        folder = Path(out if out is not None else "granjax-calibration") / "demo-data"
    if not (folder / "demo_drained.csv").exists():
        generate_demo(folder)
    drained = {"format": "csv", "path": str(folder / "demo_drained.csv"), "kind": "drained", "test_id": "test_id"}
    undrained = {"format": "csv", "path": str(folder / "demo_undrained.csv"), "kind": "undrained", "test_id": "test_id"}
    doc = {"title": "demo: recover the documented parameters from granjax-generated noisy data",
           "law": {"name": "evesque"}, "fit": {"free": list(DEMO_TRUE)},
           "data": [drained], "validate": [undrained],
           # The Cam-clay comparison doubles the run time (its compile); the KFS config and
           # `granjax calibrate FILE...` include it.
           "compare": {"law": "none"}}
    with warnings.catch_warnings():
        warnings.simplefilter("error", DataWarning)
        return parse_config(doc, base=folder, source="<embedded demo>")
