"""``granjax calibrate``: the job. Fit the recipe's law, fit or predict its comparison
law, checkpoint every accepted step (``progress.json``, ``--resume``), and hand what the
fits computed to the report."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._runtime import Background
from .._status import ConfigError
from ..laws import same_meaning
from ._fit import fit, prediction


def _compare_fit(name, tests, recipe, log, predict=None, start=None):
    """The comparison law ``name`` on ``tests``: refit (from its own start, or only
    ``compare.free``) or predicted, with the main fit's data, weights and settings;
    ``predict``: the tests it predicts (default: the recipe's ``[[validate]]``);
    ``start``: parameters to start a refit from (the protocol's previous row)."""
    predict = recipe.validate if predict is None else predict
    from ..laws import make_law

    law = make_law(name)
    settings = recipe.fit.replace(free=None, bounds={}, method="lm", starts=1, uncertainty="none")
    if recipe.compare.free is not None:
        # only compare.free refitted (none: a prediction)
        start = comparison_start(recipe.law, recipe.params, law)
        if not recipe.compare.free:
            if log:
                log(f"side-by-side prediction with {name} (nothing refitted)")
            return prediction(law, start, tests, settings, predict=predict)
        if log:
            log(f"side-by-side fit with {name} ({', '.join(recipe.compare.free)} free):")
        return fit(law, tests, settings.replace(free=recipe.compare.free, max_iter=min(settings.max_iter, 20)),
                   start=start, log=log, predict=predict)
    if start is not None:
        start = dict(law.default_params(), **{k: v for k, v in start.items() if k in law.parameter_names()})
    else:
        start = law.start_for(law.default_params(), [(t.p0, t.e0) for t in tests])
    if log:
        log(f"side-by-side fit with {name} (its own start, run to convergence):")
    return fit(law, tests, settings.replace(max_iter=max(settings.max_iter, 60)), start=start, log=log,
               predict=predict)


def compare_fits(tests, recipe, log, predict=None, starts=None, failed=None):
    """Every comparison law of the recipe on ``tests`` (:func:`_compare_fit`); a failed one
    is logged, recorded in ``failed`` (``{name: message}``) and left out, so that it does
    not lose the main fit. ``starts``: ``{name: parameters}`` to start refits from.
    Returns ``[(name, result)]``."""
    out = []
    for name in recipe.compare.laws:
        try:
            out.append((name, _compare_fit(name, tests, recipe, log, predict, start=(starts or {}).get(name))))
        except Exception as exc:  # noqa: BLE001 - a comparison must not lose the main fit
            if log:
                log(f"  comparison fit with {name} failed: {exc}")
            if failed is not None:
                failed[name] = f"{type(exc).__name__}: {exc}"
    return out


def comparisons_beside(tests, recipe, log, **kwargs):
    """``(start, result)`` for the recipe's comparison fits on ``tests`` beside a fit of
    the recipe's law (they need nothing of it). ``start()``, the fit's ``on_traced``,
    starts :func:`compare_fits` (``kwargs`` its own) in a thread of its own, once the main
    fit's program is traced: their tracing would otherwise take turns with its under
    Python's lock, where now the main program compiles while theirs trace. ``result()``
    waits for them, writes their log (held until then) to ``log``, and returns their
    ``[(name, result)]`` (none where the recipe compares no law)."""
    held, running = [], []

    def start():
        if recipe.compare.laws and not running:
            running.append(Background(compare_fits, tests, recipe, held.append if log else None, **kwargs))

    def result():
        out = running[0].result() if running else []
        for line in held:
            log(line)
        return out

    return start, result


#: The cross-kind protocol: the kinds each row fits (the others are predicted).
PROTOCOL = (("drained", ("drained",)), ("drained + oedometric", ("drained", "oedometric")),
            ("all", ("drained", "oedometric", "undrained")))


def protocol_rows(label, results, tests, fitted_ids):
    """One protocol row's table entries for each law's result."""
    from ._report import convergence, kind_table

    roles = {t.id: "fitted" if t.id in fitted_ids else "predicted" for t in tests}
    rows = []
    for res in results:
        table = kind_table(res.evaluation.scores, tests, roles)
        conv = convergence(res)
        for role, by_kind in table.items():
            for kind, by_q in by_kind.items():
                for q, d in by_q.items():
                    rows.append({"protocol": label, "law": res.law.name, "role": role, "kind": kind, "quantity": q,
                                 "median": d["median"], "worst": d["worst"], "n": d["n"],
                                 "converged": bool(conv["converged"]), "stop_reason": conv["stop_reason"],
                                 "iterations": conv["iterations"],
                                 "grad_norm_relative": conv.get("grad_norm_relative"), "loss": float(res.loss),
                                 "not_informed": list(conv.get("not_informed", ()))})
    return rows


def cross_kind_protocol(recipe, log, done=None):
    """Run the cross-kind protocol on every test of the recipe (``[[data]]`` and
    ``[[validate]]``): for each row of :data:`PROTOCOL` with tests to fit, the recipe's law
    and every comparison law fitted on those kinds, the rest predicted. Each row's fits
    start from the previous row's optimum of the same law (the first from the recipe's
    starts): a row adds kinds to the last, so its optimum is near (and a cold start with
    undrained tests can sit where their paths fail).

    Args:
        recipe: the :class:`~granjax.calibration._recipe.Recipe`.
        log: where progress goes.
        done: ``(fitted ids, predicted ids, [(name, result)])`` of fits already made (the
            recipe's own), reused where a row fits and predicts the same tests.

    Returns:
        The protocol's rows (:func:`protocol_rows`), for ``fit.json``'s ``cross_kind.protocol``.
    """
    everything = list(recipe.data) + list(recipe.validate)
    rows, seen, previous = [], set(), None
    for label, kinds in PROTOCOL:
        fitted = [t for t in everything if t.kind in kinds]
        predicted = [t for t in everything if t.kind not in kinds]
        key = tuple(t.id for t in fitted)
        if not fitted or key in seen:
            continue
        seen.add(key)
        ids = set(key)
        if done is not None and ids == set(done[0]) and {t.id for t in predicted} == set(done[1]):
            results = done[2]
        else:
            if log:
                log(f"\ncross-kind protocol: fitted on {label} ({len(fitted)} tests), {len(predicted)} predicted")
            start = dict(recipe.params, **(previous[0][1].params if previous else {}))
            starts = {name: r.params for name, r in previous[1:]} if previous else None
            start_comparisons, comparisons = comparisons_beside(fitted, recipe, log, predict=predicted, starts=starts)
            main = fit(recipe.law, fitted, recipe.fit.replace(uncertainty="none"), start=start, log=log,
                       predict=predicted, on_traced=start_comparisons)
            results = [(recipe.law.name, main)] + comparisons()
        previous = results
        rows += protocol_rows(label, [r for _, r in results], everything, ids)
    return rows



def comparison_start(main_law, params, law):
    """Start of the comparison ``law`` from the main law's ``params``: the parameters that
    mean the same in both (:func:`~granjax.laws._parameters.same_meaning`: the critical state
    line's ``Gamma``, ``lam``, ``p_ref``; Rowe's ``M`` is not Cam-clay's), the comparison
    law's defaults for the rest."""
    main, mine = main_law.parameter_table(), law.parameter_table()
    return dict(law.default_params(), **{k: v for k, v in params.items() if same_meaning(main.get(k), mine.get(k))})


def log_cross_kind(ck, log):
    """Print the cross-kind table (and the protocol's, when it ran)."""
    from ._kinds import table_entries

    log("\nacross kinds (median / worst R²):")
    lines = {}
    for law, role, kind, q, d in table_entries(ck["table"]):
        lines.setdefault((law, role), []).append(f"{kind} {q} {d['median']:.3f} / {d['worst']:.3f}")
    for (law, role), cells in lines.items():
        log(f"  {law:<14} {role:<9} " + "; ".join(cells))
    if ck.get("protocol"):
        log("cross-kind protocol (fitted on: law, then predicted kinds' median / worst R²):")
        last = None
        for r in ck["protocol"]:
            head = (r["protocol"], r["law"])
            if head != last:
                conv = "converged" if r["converged"] else f"NOT converged ({r['stop_reason']})"
                log(f"  fitted on {r['protocol']}: {r['law']} ({conv}, loss {r['loss']:.4e})")
                last = head
            log(f"      {r['role']:<9} {r['kind']:<10} {r['quantity']:<4} {r['median']:.3f} / {r['worst']:.3f}"
                f" ({r['n']} tests)")


def log_uncertainty(u, log):
    """Print the uncertainty's intervals, noise levels and coverage."""
    log(f"uncertainty ({u['method']}, {u['samples']} samples, {u['failed_samples']} left out, "
        f"{u['seconds']:.1f} s): 5-95 % intervals")
    for k, v in u["parameters"].items():
        mcmc = f", R-hat {v['rhat']:.3f}, ESS {v['ess']:.0f}" if v.get("rhat") is not None else ""
        log(f"  {k:<10} {v['q05']:.5g} .. {v['q95']:.5g}  (mean {v['mean']:.5g}, sd {v['sd']:.2g}{mcmc})")
    if u.get("divergences") is not None:
        log(f"  {u['divergences']} divergent draws of {u['draws']}")
    log("  noise: " + "; ".join(f"{kind} {q} {100 * d['sigma']:.2g} %" + ("" if d["from"].startswith("fitted") else
                                                                          f" ({d['from']})")
                                for kind, qs in u["noise"].items() for q, d in qs.items()))
    if u["coverage_predicted"]:
        log("  coverage of the predicted tests' 90 % bands (median): " + ", ".join(
            f"{k} {v:.2f}" for k, v in u["coverage_predicted"].items()))


PROGRESS = "progress.json"


def _progress_key(recipe, fitted):
    """What a checkpoint must match to be resumed: the law, the free set, the fitted tests."""
    return {"law": recipe.law.name, "free": list(recipe.free), "tests": [t.id for t in fitted]}


def read_progress(out, recipe, fitted):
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
    want = _progress_key(recipe, fitted)
    if key != want:
        diff = ", ".join(f"{k}: {key.get(k)!r} there, {v!r} here" for k, v in want.items() if key.get(k) != v)
        raise ConfigError(f"--resume: {path} belongs to another calibration ({diff}); use another -o or drop --resume")
    return {"params": params, "history": history, "loss": float(doc["loss"]), "finished": bool(doc.get("finished"))}


def run(recipe, out, log=print, resume=False):
    """Fit, compare, write the report to ``out``. Every accepted step of the main fit is
    checkpointed to ``out/progress.json`` (best parameters, loss history); a run that
    is interrupted (Ctrl-C, a kill) keeps it, and ``resume=True`` starts from it."""
    from ._figure_worker import FigureWorker

    # the report's second figure process, started first: its imports run beside the fit
    with FigureWorker() as figures:
        return _run(recipe, out, log, resume, figures)


def log_reading(tests, log):
    """How each CSV file's columns were read (once a file), and each extension or
    non-standard drained test's path: what a user checks before trusting a fit."""
    from ._labtest import DRAINED_PATHS, column_lines

    def plain(t):  # every column under its own name, in the default unit, nothing computed
        r = t.reading
        return (all(h == n for n, h in r.get("columns", {}).items()) and not r.get("derived")
                and all(u["from"] == "default" for u in r.get("units", {}).values()))

    seen = set()
    for t in tests:
        if t.source not in seen and column_lines(t) and not plain(t):
            seen.add(t.source)
            log(f"{t.source}:")
            for line in column_lines(t):
                log(f"  {line}")
    odd = [f"{t.id} ({t.kind} extension)" if t.direction < 0 else f"{t.id} (drained, {DRAINED_PATHS[t.path]})"
           for t in tests if t.direction < 0 or (t.kind == "drained" and t.path != "sig3")]
    if odd:
        log("paths other than compression at constant cell pressure: " + ", ".join(odd))


def _run(recipe, out, log, resume, figure_worker):
    from .._io import write_json
    from ._report import write_report

    fitted = list(recipe.data)
    out = Path(out)
    start, earlier = dict(recipe.params), []
    if resume:
        got = read_progress(out, recipe, fitted)
        if got is None:
            if log:
                log(f"--resume: no {PROGRESS} in {out}/; starting afresh")
        else:
            start.update({k: v for k, v in got["params"].items() if k in recipe.law.parameter_names()})
            earlier = got["history"]
            if log:
                log(f"--resume: continuing from {out / PROGRESS} (loss {got['loss']:.6e} after "
                    f"{max(len(earlier) - 1, 0)} step(s))")
    key = _progress_key(recipe, fitted)

    best = [np.inf]

    def checkpoint(s, params, loss, history, finished=False):
        # the best point over every start so far (a later start's first steps may be worse)
        if finished or loss < best[0]:
            best[0] = min(best[0], loss)
            write_json({"key": key, "start": s, "params": params, "loss": loss, "history": earlier + history,
                        "finished": finished}, out / PROGRESS)

    if log:
        s = recipe.fit
        log_reading(list(fitted) + list(recipe.validate), log)
        log(f"calibrating {recipe.law.name} on {len(fitted)} test(s): {', '.join(t.id for t in fitted)}")
        log(f"free: {', '.join(recipe.free)}; method {s.method}, {s.starts} start(s), seed {s.seed}")
        for k, where in recipe.start_from.items():
            log(f"  start {k} = {recipe.params[k]:.5g}  ({where})")
    failed = {}
    start_comparisons, comparisons = comparisons_beside(fitted, recipe, log, failed=failed)
    res = fit(recipe.law, fitted, recipe.fit.replace(starts=1) if earlier else recipe.fit, start=start, log=log,
              on_iter=checkpoint, predict=recipe.validate, on_traced=start_comparisons)
    if earlier:
        res.history = earlier + res.history[1:]
    checkpoint(0, {k: float(v) for k, v in res.params.items()}, res.loss, res.history[len(earlier):], finished=True)
    compared = comparisons()
    compare = [r for _, r in compared]
    protocol = None
    if recipe.cross_kind:
        protocol = cross_kind_protocol(recipe, log, done=([t.id for t in fitted], [t.id for t in recipe.validate],
                                                          [(recipe.law.name, res)] + compared))
    doc = write_report(out, res, fitted, recipe.validate, recipe.settings_json(), compare=compare, log=None, protocol=protocol,
                       figure_worker=figure_worker, failed=failed)
    if log:
        w = max(len(k) for k in res.free)
        log(f"\nfitted in {res.seconds:.1f} s (loss {res.loss:.4e}, {res.n_residuals} residuals):")
        conv = doc["convergence"]
        log(f"stopped: {conv['stop_reason']} ({conv['message']}) after {conv['iterations']} step(s); "
            f"|J^T r| = {conv['grad_norm']:.2e}, cond(J^T J) = {conv['cond_JtJ']:.2e}")
        for k in res.free:
            note = doc["parameters"][k].get("se_note")
            flag = f"  ({note})" if note else ""
            log(f"  {k:<{w}} = {res.params[k]:12.6g} ± {res.se[k]:.2g}{flag}")
        for tid, d in doc["fit"].items():
            log(f"  {tid:>8}: " + ", ".join(f"R²({q}) = {v['R2']:.3f}" for q, v in d.items() if q != "status"))
        for tid, d in doc.get("validation", {}).items():
            log(f"  {tid:>8} (validation): " + ", ".join(f"R²({q}) = {v['R2']:.3f}, RMSE {v['RMSE']:.3g}"
                                                        for q, v in d.items() if q != "status"))
        for other in compare:
            log(f"  {other.law.name}: loss {other.loss:.4e} (vs {res.loss:.4e}), stopped: {other.stop_reason}")
        if "uncertainty" in doc:
            log_uncertainty(doc["uncertainty"], log)
        log_cross_kind(doc["cross_kind"], log)
        log(f"report -> {out}/report.html (and fit.json, summary.csv, summary.png, the figures)")
    return res, doc
