"""The calibration report folder: ``fit.json``, the summary table, the figures and
``report.html``, formatted from what a :class:`~granjax.FitResult` holds (its
:class:`~granjax.calibration._evaluate.Evaluation`). Nothing here runs a model."""

from __future__ import annotations

import platform
from pathlib import Path

import numpy as np

from ..driver import header
from ._kinds import COMPARED, OEDOMETER_SEATING_STRESS, table_entries
from .._io import write_json
from .._status import StopReason
from ..laws import describe
from ._critical import friction
from ._evaluate import evaluation_of
from .._plot import pyplot


#: The oedometer rule every report names (docs/calibration.md).
OEDOMETER_RULE = (f"oedometers are modelled and scored from where their first loading reaches sigma1 = "
                  f"{OEDOMETER_SEATING_STRESS:g} kPa (the seating stress), from the void ratio measured there, with "
                  "sigma3 = sigma1/2; the bedding phase below it and any later point below it are not scored")


def _versions():
    import jax

    from importlib.metadata import version

    from .._version import version as granjax_version

    # diffrax and optax by their metadata: a run of exported programs never imports
    # diffrax, a Levenberg-Marquardt fit never imports optax
    return {"granjax": granjax_version(), "jax": jax.__version__, "diffrax": version("diffrax"),
            "optax": version("optax"), "numpy": np.__version__, "python": platform.python_version()}


def convergence(res):
    """Why the fit stopped and how well it converged (``fit.json``, the console)."""
    reason = StopReason(res.stop_reason)
    return dict({"stop_reason": reason.value, "message": reason.message, "converged": reason.converged,
                 "iterations": max(len(res.history) - 1, 0)}, **res.diagnostics)


#: Why a free parameter has no standard error, by the diagnostic that lists it.
SE_NOTES = {"on_bound": "on a bound: the standard error is meaningless",
            "not_informed": "not informed by the fitted tests (its Jacobian column is round-off): "
                            "left at its start, no standard error"}


def parameter_flags(diagnostics, name):
    """``fit.json``'s flags of free parameter ``name`` (``{"on_bound": True, ...,
    "se_note": why}``, empty for a parameter with a standard error)."""
    flags = [d for d in SE_NOTES if name in diagnostics.get(d, ())]
    return dict({d: True for d in flags}, se_note="; ".join(SE_NOTES[d] for d in flags)) if flags else {}


def fit_summary(res, settings=None):
    """The ``fit.json`` document of a :class:`~granjax.FitResult` (its evaluation's
    scores: ``fit`` for the fitted tests, ``validation`` for the predicted ones)."""
    ev = evaluation_of(res)
    free = list(res.free)
    doc = {
        "law": res.law.name,
        "parameters": {k: dict({"value": res.params[k], "se": res.se[k]}, **parameter_flags(res.diagnostics, k))
                       for k in free},
        "convergence": convergence(res),
        "fixed": {k: float(v) for k, v in res.params.items() if k not in free},
        "parameter_table": describe(res.law.parameter_table()),
        "correlation": {"names": free, "matrix": np.asarray(res.correlation).tolist()},
        "loss": res.loss,
        "n_residuals": res.n_residuals,
        "method": res.method,
        "seconds": res.seconds,
        "starts": res.starts,
        "history": res.history,
        "friction": friction(res),
        "fit": ev.scores_of("fitted"),
        "tests": [{"id": t.id, "kind": t.kind, "p0": t.p0, "e0": t.e0, "source": t.source} for t in ev.fitted],
        "settings": settings or {},
        "versions": _versions(),
    }
    if ev.predicted:
        doc["validation"] = ev.scores_of("predicted")
    if res.uncertainty is not None:
        doc["uncertainty"] = uncertainty_summary(res.uncertainty, {t.id: t.kind for t in ev.predicted})
    return doc


def uncertainty_summary(u, predicted):
    """``fit.json``'s ``uncertainty``: what the uncertainty computed, less its bands (in
    ``bands.csv``) and covariance; ``predicted``: ``{test id: kind}`` of the predicted
    tests, whose coverage is summarised per kind (median)."""
    by_kind = {}
    for tid, kind in predicted.items():
        if tid in u["coverage"]:
            by_kind.setdefault(kind, []).append(u["coverage"][tid])
    out = {"method": u["method"], "samples": u["samples"], "failed_samples": u["failed_samples"],
           "seconds": u["seconds"], "band": "5-95 %",
           "parameters": {k: dict({"rhat": None, "ess": None}, **v) for k, v in u["parameters"].items()},
           "noise": u["noise"], "coverage": u["coverage"],
           "coverage_predicted": {k: float(np.median(v)) for k, v in by_kind.items()},
           "divergences": u.get("divergences")}
    if u["method"] == "nuts":
        out.update({k: u[k] for k in ("chains", "draws", "warmup", "step_sizes", "integration_steps",
                                      "noise_posterior", "budget_s", "stopped_by_budget")})
        # where the Gaussian at the optimum and the sampled posterior part: the mean's shift
        # in the Gaussian's sd, and the ratio of the sds
        out["laplace_comparison"] = {
            k: {"laplace_mean": g["mean"], "laplace_sd": g["sd"],
                "mean_shift_in_sd": (u["parameters"][k]["mean"] - g["mean"]) / g["sd"] if g["sd"] > 0 else None,
                "sd_ratio": u["parameters"][k]["sd"] / g["sd"] if g["sd"] > 0 else None}
            for k, g in u["laplace"].items()}
    return out


def write_bands(path, bands):
    """``bands.csv``: per test, quantity and scoring point, the measured value and the 5-95 %
    bands of the model and of the model plus noise."""
    with Path(path).open("w") as fh:
        fh.write("test,quantity,control,measured,model_q05,model_q95,predictive_q05,predictive_q95\n")
        for tid, b in bands.items():
            for q, d in b.items():
                if q in ("x", "data"):
                    continue
                (m_lo, m_hi), (p_lo, p_hi) = d["model"], d["predictive"]
                for i, x in enumerate(b["x"]):
                    fh.write(f"{tid},{q},{x!r},{b['data'][q][i]!r},{m_lo[i]!r},{m_hi[i]!r},{p_lo[i]!r},{p_hi[i]!r}\n")
    return path


def plot_fit(res, tests, path, curves, title=None, compare=None):
    """Data (dots) vs model (lines): q-eps1, epsv-eps1, q-p, e-ln p (drained/undrained);
    e-sig1 for oedometers. ``curves``: the model curves ``{"main": {test id: columns},
    "compare": ...}`` computed by :func:`write_report`; ``compare``: the FitResult drawn
    dashed."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5))
    (a, b), (c, d) = axes
    pairs = [((t, curves["main"][t.id]), (t, curves["compare"][t.id]) if t.id in curves.get("compare", {}) else None)
             for t in tests]
    for k, ((t, m), o) in enumerate(pairs):
        col = f"C{k % 10}"
        x = t.data
        if t.kind == "oedometric":
            d.plot(x["sig1"], x["e"], ".", ms=3, color=col, label=t.id)
            d.plot(m["sig1"], m["e"], "-", color=col)
            continue
        a.plot(x["eps1"] * 100, x["q"], ".", ms=2, color=col)
        a.plot(m["eps1"] * 100, m["q"], "-", color=col, label=t.id)
        if "epsv" in x:
            b.plot(x["eps1"] * 100, x["epsv"] * 100, ".", ms=2, color=col)
        b.plot(m["eps1"] * 100, m["epsv"] * 100, "-", color=col)
        c.plot(x["p"], x["q"], ".", ms=2, color=col)
        c.plot(m["p"], m["q"], "-", color=col)
        if "e" in x:
            d.plot(x["p"], x["e"], ".", ms=2, color=col)
        d.plot(m["p"], m["e"], "-", color=col)
        if o is not None:
            a.plot(o[1]["eps1"] * 100, o[1]["q"], "--", lw=0.8, color=col)
            b.plot(o[1]["eps1"] * 100, o[1]["epsv"] * 100, "--", lw=0.8, color=col)
            c.plot(o[1]["p"], o[1]["q"], "--", lw=0.8, color=col)
            d.plot(o[1]["p"], o[1]["e"], "--", lw=0.8, color=col)
    a.set(xlabel="ε1 [%]", ylabel="q [kPa]")
    b.set(xlabel="ε1 [%]", ylabel="εv [%] (compression +)")
    c.set(xlabel="p [kPa]", ylabel="q [kPa]")
    d.set(xlabel="p or σ1 [kPa]", ylabel="e", xscale="log")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    a.legend(fontsize=6, ncol=2)
    fig.suptitle(title or f"{res.law.name}: data (dots) and model (lines)"
                 + (f", dashed: {compare.law.name}" if compare is not None else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_residuals(sampled, path):
    """Weighted residuals of the fit per test (``sampled``: the evaluation's model values
    at the fit's sampled points, ``[(group, values)]``)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for g, vals in sampled:
        for i, t in enumerate(g.tests):
            for j, q in enumerate(COMPARED[g.kind][:2]):
                r = (np.asarray(vals[q][i]) - np.asarray(g.data[q][i])) * float(g.weight[q][i]) * np.sqrt(g.x.shape[1])
                axes[j].plot(np.asarray(g.x[i]) * (100 if g.kind != "oedometric" else 1), r, ".-", ms=2, lw=0.5,
                             label=t.id)
                axes[j].set(ylabel=f"weighted residual of {q} [-]", xlabel="control (ε1 [%] or σ1 [kPa])")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


CURVE_COLUMNS = ("eps1", "sig1", "sig3", "p", "q", "epsv", "e")


def write_model_curves(path, doc, curves):
    """``model_curves.csv``: every law's curve on every test (law, test, then the columns)."""
    from ._figures import law_labels

    names = law_labels(doc)
    with Path(path).open("w") as fh:
        fh.write("law,test," + ",".join(header(c) for c in CURVE_COLUMNS) + "\n")
        for role, by_test in curves.items():
            for tid, c in by_test.items():
                for i in range(len(c["eps1"])):
                    fh.write(f"{names[role]},{tid}," + ",".join(repr(float(c[k][i])) for k in CURVE_COLUMNS) + "\n")
    return path


def write_rows_csv(path, rows):
    from ._figures import columns_of

    cols = columns_of(rows)
    with Path(path).open("w") as fh:
        fh.write(",".join(cols) + "\n")
        for r in rows:
            fh.write(",".join("" if r.get(c) is None else (f"{r[c]:.6g}" if isinstance(r[c], float) else str(r[c]))
                              for c in cols) + "\n")
    return path


def _same_tests(role, given, held):
    if given is not None and [t.id for t in given] != [t.id for t in held]:
        raise ValueError(f"write_report: {role} tests {[t.id for t in given]} are not those the result was evaluated "
                         f"on ({[t.id for t in held]}); call granjax.evaluate_fit(result, tests, predicted) first")


def kind_table(scores, tests, roles) -> dict:
    """Median and worst R² per role (``fitted``, ``predicted``), kind and compared quantity.

    Args:
        scores: ``{test id: {quantity: {"R2", ...}}}`` (an evaluation's, or ``fit.json``'s
            ``fit`` and ``validation`` merged).
        tests: the tests, for their kinds.
        roles: ``{test id: "fitted" | "predicted"}``.

    Returns:
        ``{role: {kind: {quantity: {"median", "worst", "n", "tests"}}}}``, only where there
        are tests (a non-finite R², a failed run, counts as the worst).
    """
    table = {}
    for role in ("fitted", "predicted"):
        for kind, quantities in COMPARED.items():
            group = [t for t in tests if t.kind == kind and roles.get(t.id, "fitted") == role and t.id in scores]
            for q in quantities:
                r2 = [(t.id, scores[t.id][q]["R2"]) for t in group if q in scores[t.id]]
                if r2:
                    vals = np.array([v if np.isfinite(v) else -np.inf for _, v in r2])
                    table.setdefault(role, {}).setdefault(kind, {})[q] = {
                        "median": float(np.median(vals)), "worst": float(vals.min()), "n": len(r2),
                        "tests": [i for i, _ in r2]}
    return table


def cross_kind(doc, tests, roles) -> dict:
    """The cross-kind validation table of a report, from its stored scores: for each law
    (by its label), :func:`kind_table` of its fitted and predicted tests."""
    from ._figures import law_doc, law_labels, scored_roles

    labels = law_labels(doc)
    out = {}
    for law_role in scored_roles(doc):
        d = law_doc(doc, law_role)
        out[labels[law_role]] = kind_table(dict(d.get("fit", {}), **d.get("validation", {})), tests, roles)
    return out


def cross_kind_rows(table) -> list[dict]:
    """The cross-kind table as ``summary.csv`` rows below the per-test rows, in their
    columns: ``test`` is ``median`` or ``worst``, then kind and role, then the R² of each
    quantity and law."""
    rows = {}
    for law, role, kind, q, d in table_entries(table):
        for stat in ("median", "worst"):
            row = rows.setdefault((role, kind, stat), {"test": stat, "kind": kind, "role": role})
            row[f"R2 {q} [{law}]"] = d[stat]
    return [rows[k] for k in sorted(rows, key=lambda k: (k[0] != "fitted", k[1], k[2] != "median"))]


def _as_list(compare):
    if compare is None:
        return []
    return list(compare) if isinstance(compare, (list, tuple)) else [compare]


def write_report(out, res, tests=None, validate=None, settings=None, compare=None, log=print, protocol=None,
                 figure_worker=None, failed=None):
    """Write the report folder ``out`` from what the fits computed.

    Args:
        out: the folder (created).
        res: the main :class:`~granjax.FitResult`, with its evaluation (:func:`granjax.fit`
            and :func:`granjax.prediction` compute it; :func:`granjax.evaluate_fit` adds
            it to a result that has none).
        tests: the fitted tests, checked against the evaluation's (default: those).
        validate: the predicted tests, checked likewise.
        settings: the recipe's settings, stored in ``fit.json``.
        compare: comparison :class:`~granjax.FitResult` (one or a list), each with an
            evaluation on the same tests, drawn beside the main law.
        log: where the list of written files goes (``None``: nowhere).
        protocol: the cross-kind protocol's rows (``granjax calibrate --cross-kind``),
            stored under ``cross_kind.protocol`` and shown in ``report.html``.
        figure_worker: a :class:`~granjax.calibration._figure_worker.FigureWorker` that
            draws the per-kind test figures while this process draws the others (the
            command line's calibration passes one); the same files either way.
        failed: ``{law name: message}`` of comparison fits that failed (listed under
            ``comparisons`` with their ``error``).

    Returns:
        The ``fit.json`` document.

    Raises:
        ValueError: a result holds no evaluation, or not of these tests.
    """
    from ._figures import (comparison_role, plot_critical_state, plot_stress_dilatancy, plot_summary, plot_tests,
                           summary_rows)
    from ._html import write_html

    ev = evaluation_of(res)
    _same_tests("fitted", tests, ev.fitted)
    _same_tests("predicted", validate, ev.predicted)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tests, everything = list(ev.fitted), list(ev.fitted) + list(ev.predicted)
    roles = dict({t.id: "fitted" for t in ev.fitted}, **{t.id: "predicted" for t in ev.predicted})
    doc = fit_summary(res, settings)
    curves = {"main": dict(ev.curves)}
    if res.uncertainty is not None:  # drawn under the main law's curves
        curves["band"] = res.uncertainty["bands"]
    drawn = []
    comparisons = []
    for k, other_res in enumerate(_as_list(compare)):
        role = comparison_role(k)
        try:
            other = evaluation_of(other_res)
            _same_tests("comparison's", everything, list(other.fitted) + list(other.predicted))
            # (the settings' start values are the recipe's law's; a comparison starts from its own)
            comparisons.append(fit_summary(other_res, {k: v for k, v in (settings or {}).items() if k != "start"}))
            curves[role] = dict(other.curves)
            drawn.append(other_res)
        except ValueError as exc:  # a comparison must not lose the main report
            comparisons.append({"law": other_res.law.name, "error": str(exc)})
    comparisons += [{"law": name, "error": message} for name, message in (failed or {}).items()]
    if comparisons:
        doc["comparisons"] = comparisons
        doc["comparison"] = comparisons[0]  # the first, where one comparison is read
    doc["oedometer_rule"] = OEDOMETER_RULE
    doc["cross_kind"] = {"table": cross_kind(doc, everything, roles)}
    if protocol is not None:
        doc["cross_kind"]["protocol"] = protocol
    write_json(doc, out / "fit.json")
    write_model_curves(out / "model_curves.csv", doc, {k: v for k, v in curves.items() if k != "band"})
    if res.uncertainty is not None:
        write_bands(out / "bands.csv", res.uncertainty["bands"])
    rows = summary_rows(doc, everything, roles)
    write_rows_csv(out / "summary.csv", rows + cross_kind_rows(doc["cross_kind"]["table"]))
    names = [doc["law"]] + [c["law"] for c in comparisons if "fit" in c]
    # the per-kind test figures (about half of the drawing) in the worker, if there is one
    per_kind = (figure_worker.submit(plot_tests, doc, everything, roles, curves, out) if figure_worker is not None
                else None)
    plot_summary(rows, out / "summary.png", title="R² per test: " + ", ".join(names))
    plot_fit(res, tests, out / "fit.png", curves, compare=drawn[0] if drawn else None)
    M = res.params.get("M") if res.law.name.startswith("evesque") else None
    dilatancy = plot_stress_dilatancy(doc, everything, roles, curves, out / "stress_dilatancy.png", M=M)
    critical = plot_critical_state(doc, everything, roles, curves, out / "critical_state.png")
    plot_residuals(ev.sampled, out / "residuals.png")
    per_kind = per_kind.result() if per_kind is not None else plot_tests(doc, everything, roles, curves, out)
    figures = ([p.name for p in per_kind] + (["critical_state.png"] if critical else [])
               + (["stress_dilatancy.png"] if dilatancy else []))
    files = ["fit.json", "summary.csv", "summary.png", "model_curves.csv", *(["bands.csv"] if res.uncertainty else []),
             "fit.png", *figures, "residuals.png"]
    write_html(out / "report.html", doc, rows, figures=["summary.png", "fit.png", *figures, "residuals.png"])
    files.append("report.html")
    if log:
        log(f"wrote {out}/ ({', '.join(files)})")
    return doc
