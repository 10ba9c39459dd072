"""``granjax calibrate``: the job. Fit the recipe's law, fit or predict its comparison
law, checkpoint every accepted step (``progress.json``, ``--resume``), and hand what the
fits computed to the report."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._status import ConfigError
from ..laws._parameters import same_meaning
from ._fit import fit, prediction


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
                              kind_weights=cfg["kind_weights"], predict=cfg["validate"])
        if log:
            log(f"side-by-side fit with {name} ({', '.join(cfg['compare_free'])} free):")
        return fit(law, tests, free=tuple(cfg["compare_free"]), start=start, n_points=cfg["n_points"], method="lm",
                   max_iter=min(cfg["max_iter"], 20), weights=cfg["test_weights"],
                   quantity_weights=cfg["quantity_weights"], kind_weights=cfg["kind_weights"], log=log,
                   predict=cfg["validate"])
    start = dict(law.default_params())
    if isinstance(law, CamClay):
        start = camclay_start(tests, start)
    if log:
        log(f"side-by-side fit with {name} (its own start, run to convergence):")
    return fit(law, tests, start=start, n_points=cfg["n_points"], method="lm", max_iter=max(cfg["max_iter"], 60),
               weights=cfg["test_weights"], quantity_weights=cfg["quantity_weights"], kind_weights=cfg["kind_weights"],
               log=log, predict=cfg["validate"])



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
              quantity_weights=cfg["quantity_weights"], kind_weights=cfg["kind_weights"], log=log, on_iter=checkpoint,
              predict=cfg["validate"])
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
