"""``granjax sweep CONFIG.toml [-o DIR]``: config, run, outputs and plots (docs/sweep.md).

Writes to ``DIR``: ``samples.csv``, ``quantities.csv`` and ``quantities.npz`` (inputs,
quantities, status per run), ``indices.json`` (Sobol indices with bootstrap intervals
for a Saltelli design, local Jacobians and elasticities, the tornado table, failures),
``tornado.png``, ``scatter.png`` and (Saltelli) ``indices.png``; ``chunks/`` holds the
finished chunks, so rerunning the same command after an interruption resumes.
"""

from __future__ import annotations

import csv
import json
import platform
import time
from pathlib import Path

import jax
import numpy as np

from .._status import Status
from ..driver import toml_number, parse_program, read_toml
from ._designs import DESIGNS, Variable, make_design
from .._status import ConfigError
from ._sobol import complete_rows, restrict, sobol_indices
from ._model import make_sweep
from ._store import ChunkStore, sweep_key
from ._sweep import SweepResult, evaluate_sweep, local_sensitivities, tornado

_SWEEP_KEYS = {"design", "n", "seed", "chunk", "devices", "quantities", "variables", "bootstrap",
               "confidence", "local", "tornado"}


def parse_variables(spec) -> tuple[Variable, ...]:
    if not isinstance(spec, dict) or not spec:
        raise ConfigError("sweep.variables: expected a table of variables, e.g. M = {dist = \"uniform\", low = 1.6, high = 2.4}")
    out = []
    for name, v in spec.items():
        where = f"sweep.variables.{name}"
        if not isinstance(v, dict):
            raise ConfigError(f"{where}: expected a table like {{dist = \"uniform\", low = 1, high = 2}}")
        dist = v.get("dist", "uniform")
        keys = ("low", "high") if dist in ("uniform", "loguniform") else ("mean", "std")
        unknown = set(v) - {"dist", "nominal", *keys}
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(unknown))} for dist {dist!r} "
                              f"(give {', '.join(keys)}, optionally nominal)")
        missing = [k for k in keys if k not in v]
        if missing:
            raise ConfigError(f"{where}: missing {', '.join(missing)} for dist {dist!r}")
        nominal = toml_number(v["nominal"], f"{where}.nominal") if "nominal" in v else None
        try:
            out.append(Variable(name, dist, toml_number(v[keys[0]], f"{where}.{keys[0]}"),
                                toml_number(v[keys[1]], f"{where}.{keys[1]}"), nominal))
        except ValueError as exc:
            raise ConfigError(str(exc)) from exc
    return tuple(out)


def parse_sweep(doc: dict, source="<dict>"):
    """A parsed TOML document to ``(sweep, design, settings)``."""
    if not isinstance(doc, dict) or "sweep" not in doc:
        raise ConfigError(f"{source}: missing the [sweep] table")
    doc = dict(doc)
    spec = doc.pop("sweep")
    unknown = set(spec) - _SWEEP_KEYS
    if unknown:
        raise ConfigError(f"sweep: unknown key(s) {', '.join(sorted(unknown))} (allowed: {', '.join(sorted(_SWEEP_KEYS))})")
    cfg = parse_program(doc, source)
    variables = parse_variables(spec.get("variables"))
    kind = spec.get("design", "saltelli")
    if kind not in DESIGNS:
        raise ConfigError(f"sweep.design = {kind!r}; use one of {', '.join(DESIGNS)}")
    settings = {
        "design": kind,
        "n": spec.get("n", 256 if kind != "grid" else 5),
        "seed": int(spec.get("seed", 0)),
        "chunk": int(spec.get("chunk", 1024)),
        "devices": spec.get("devices"),
        "bootstrap": int(spec.get("bootstrap", 200)),
        "confidence": float(spec.get("confidence", 0.95)),
        "local": bool(spec.get("local", True)),
        "tornado": bool(spec.get("tornado", True)),
    }
    if settings["chunk"] < 1:
        raise ConfigError(f"sweep.chunk = {settings['chunk']}: must be >= 1")
    if not 0 < settings["confidence"] < 1:
        raise ConfigError(f"sweep.confidence = {settings['confidence']}: must be in (0, 1)")
    quantities = spec.get("quantities")
    if not isinstance(quantities, list) or not quantities:
        raise ConfigError("sweep.quantities: expected a list like [\"peak_eta\", \"epsv_at(eps1=0.05)\"]")
    initial = {k: v for k, v in doc["initial"].items()}
    try:
        design = make_design(kind, variables, settings["n"], settings["seed"])
        sweep = make_sweep(cfg.law, cfg.params, cfg.program, initial, [v.name for v in variables], quantities,
                           cfg.options)
        sweep.check(design.x[0])
    except ValueError as exc:
        raise ConfigError(str(exc) if str(exc).startswith(("sweep", "initial", "law")) else f"sweep: {exc}") from exc
    return sweep, design, settings


def load_sweep(path):
    return parse_sweep(read_toml(path, "sweep config"), source=str(path))


def run_sweep(sweep, design, settings, folder, progress=True) -> SweepResult:
    """Evaluate (resuming from ``folder/chunks``), compute indices, write every output."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    key = sweep_key(design, sweep, settings["chunk"])
    store = ChunkStore(folder, key)
    _write_samples(folder / "samples.csv", design)
    q, status = evaluate_sweep(sweep, design.x, chunk=settings["chunk"], devices=settings["devices"], progress=progress,
                         store=store)
    result = SweepResult(design, sweep.labels, q, status)
    result.info = {"wall_s": time.perf_counter() - t0, "n_runs": len(design), "key": key}
    _write_quantities(folder, result)
    if design.kind == "saltelli":
        result.sobol = _sobol(result, settings)
    if settings["local"]:
        result.local = local_sensitivities(sweep, np.array([v.center for v in design.variables]))
    if settings["tornado"]:
        result.tornado = tornado(sweep, design, chunk=settings["chunk"], devices=settings["devices"])
    _write_json(folder / "indices.json", result, settings)
    _plots(folder, result)
    return result


def _sobol(result, settings):
    n, d = result.design.n_base, len(result.design.variables)
    rows = complete_rows(result.ok & np.all(np.isfinite(result.quantities), axis=1), n, d)
    out = {"n_base": n, "n_base_used": int(rows.sum())}
    if rows.sum() < 2:
        out["error"] = "fewer than two base rows with every run successful; no indices"
        return out
    y = restrict(result.quantities, rows, n, d)
    idx = sobol_indices(y, int(rows.sum()), d, bootstrap=settings["bootstrap"], confidence=settings["confidence"],
                        seed=settings["seed"])
    out.update({k: np.asarray(v) for k, v in idx.items()})
    return out


def _write_samples(path, design):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["run", *design.names])
        for i, row in enumerate(design.x):
            w.writerow([i, *(f"{v:.17g}" for v in row)])


def _write_quantities(folder, result):
    names, labels = result.design.names, result.labels
    np.savez(folder / "quantities.npz", x=result.design.x, names=np.array(names), labels=np.array(labels),
             quantities=result.quantities, status=result.status, kind=result.design.kind,
             n_base=result.design.n_base)
    with open(folder / "quantities.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["run", *names, *labels, "status"])
        for i in range(len(result.status)):
            w.writerow([i, *(f"{v:.17g}" for v in result.design.x[i]),
                        *(f"{v:.17g}" for v in result.quantities[i]), int(result.status[i])])


def _jsonable(a):
    if isinstance(a, dict):
        return {k: _jsonable(v) for k, v in a.items()}
    if isinstance(a, (np.ndarray, np.generic)):
        a = np.asarray(a)
        return np.where(np.isfinite(a), a, np.nan).tolist() if a.dtype.kind == "f" else a.tolist()
    return a


def _failures(result):
    out = {}
    codes, counts = np.unique(result.status[result.status != Status.OK.code], return_counts=True)
    out["status"] = {Status(int(c)).name: int(n) for c, n in zip(codes, counts)}
    out["status_messages"] = {Status(int(c)).name: Status(int(c)).message for c in codes}
    nan = ~np.isfinite(result.quantities) & result.ok[:, None]
    out["undefined_in_successful_runs"] = {
        lab: int(nan[:, j].sum()) for j, lab in enumerate(result.labels) if nan[:, j].any()}
    out["note"] = ("a quantity is NaN where a run failed (status) or where it is undefined for a successful run "
                   "(e.g. a strain level the program never reaches)")
    return out


def _write_json(path, result, settings):
    doc = {
        "variables": [dict(name=v.name, dist=v.dist, a=v.a, b=v.b, nominal=v.center) for v in result.design.variables],
        "quantities": list(result.labels),
        "design": {"kind": result.design.kind, "runs": len(result.design), "n_base": result.design.n_base},
        "settings": settings,
        "failures": _failures(result),
        "info": result.info,
        "versions": {"jax": jax.__version__, "python": platform.python_version(),
                     "devices": [str(d) for d in jax.local_devices()]},
    }
    if result.sobol is not None:
        s = result.sobol
        doc["sobol"] = {"n_base": s["n_base"], "n_base_used": s["n_base_used"]}
        if "error" in s:
            doc["sobol"]["error"] = s["error"]
        else:
            doc["sobol"]["confidence"] = settings["confidence"]
            doc["sobol"]["by_quantity"] = {
                lab: {key: dict(zip(result.design.names, np.asarray(s[key])[:, j].tolist()))
                      for key in ("S1", "S1_lo", "S1_hi", "ST", "ST_lo", "ST_hi")}
                for j, lab in enumerate(result.labels)}
    if result.local is not None:
        loc = result.local
        doc["local"] = {"x0": dict(zip(result.design.names, loc["x0"].tolist())),
                        "q0": dict(zip(result.labels, _jsonable(loc["q0"]))),
                        "status": Status(int(loc["status"])).name,
                        "jacobian": {lab: dict(zip(result.design.names, _jsonable(loc["jacobian"][j])))
                                     for j, lab in enumerate(result.labels)},
                        "elasticity": {lab: dict(zip(result.design.names, _jsonable(loc["elasticity"][j])))
                                       for j, lab in enumerate(result.labels)}}
    if result.tornado is not None:
        t = result.tornado
        doc["tornado"] = {lab: {name: {"low": float(t["low"][i, j]), "high": float(t["high"][i, j]),
                                       "range": list(result.design.variables[i].range)}
                                for i, name in enumerate(result.design.names)} | {"nominal": float(t["nominal"][j])}
                          for j, lab in enumerate(result.labels)}
    path.write_text(json.dumps(_jsonable(doc), indent=2, allow_nan=True))


def _plots(folder, result):
    from .._plot import pyplot

    plt = pyplot()

    names, labels = result.design.names, result.labels
    k, d = len(labels), len(names)
    ok = result.ok
    # scatter matrix: quantities (rows) against inputs (columns)
    sel = np.flatnonzero(ok)[:3000]
    fig, axes = plt.subplots(k, d, figsize=(2.4 * d + 0.5, 2.0 * k + 0.5), squeeze=False)
    for i in range(k):
        for j in range(d):
            ax = axes[i, j]
            ax.plot(result.design.x[sel, j], result.quantities[sel, i], ".", ms=2, alpha=0.5)
            if i == k - 1:
                ax.set_xlabel(names[j])
            if j == 0:
                ax.set_ylabel(labels[i], fontsize=8)
    fig.suptitle(f"{len(result.status)} runs ({result.design.kind}), {int((~ok).sum())} failed")
    fig.tight_layout()
    fig.savefig(folder / "scatter.png", dpi=110)
    plt.close(fig)
    if result.tornado is not None:
        t = result.tornado
        fig, axes = plt.subplots(1, k, figsize=(3.6 * k + 0.5, 0.45 * d + 1.8), squeeze=False)
        for j in range(k):
            ax = axes[0, j]
            lo, hi, nom = t["low"][:, j] - t["nominal"][j], t["high"][:, j] - t["nominal"][j], t["nominal"][j]
            order = np.argsort(np.nan_to_num(np.abs(hi - lo)))
            y = np.arange(d)
            ax.barh(y, lo[order], color="tab:blue", label="low")
            ax.barh(y, hi[order], color="tab:orange", label="high")
            ax.set_yticks(y, [names[i] for i in order])
            ax.axvline(0, color="k", lw=0.8)
            ax.set_title(f"{labels[j]}\n(nominal {nom:.4g})", fontsize=9)
        axes[0, 0].legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(folder / "tornado.png", dpi=110)
        plt.close(fig)
    s = result.sobol
    if s is not None and "error" not in s:
        fig, axes = plt.subplots(1, k, figsize=(3.2 * k + 0.5, 3.2), squeeze=False)
        x = np.arange(d)
        for j in range(k):
            ax = axes[0, j]
            for off, key, col in ((-0.18, "S1", "tab:blue"), (0.18, "ST", "tab:red")):
                val = s[key][:, j]
                err_ = np.stack([val - s[f"{key}_lo"][:, j], s[f"{key}_hi"][:, j] - val])
                ax.bar(x + off, val, 0.36, color=col, label=key, yerr=np.abs(err_), capsize=2)
            ax.set_xticks(x, names, rotation=45, ha="right", fontsize=8)
            ax.set_title(labels[j], fontsize=9)
            ax.set_ylim(-0.05, 1.05)
        axes[0, 0].legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(folder / "indices.png", dpi=110)
        plt.close(fig)


def summary(result) -> str:
    lines = [f"{len(result.status)} runs ({result.design.kind}), {int((~result.ok).sum())} failed, "
             f"{result.info.get('wall_s', float('nan')):.1f} s"]
    s = result.sobol
    if s is not None and "error" not in s:
        for j, lab in enumerate(result.labels):
            parts = ", ".join(f"{n} S1={s['S1'][i, j]:.2f} ST={s['ST'][i, j]:.2f}"
                              for i, n in enumerate(result.design.names))
            lines.append(f"  {lab}: {parts}")
    return "\n".join(lines)
