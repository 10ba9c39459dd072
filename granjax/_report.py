"""Calibration report folder: ``fit.json`` and PNG plots (SPEC §6)."""

from __future__ import annotations

import platform
from pathlib import Path

import numpy as np

from ._calibrate import COMPARED, scores
from ._io import write_json
from ._plot import pyplot


def _versions():
    import diffrax
    import jax
    import optax

    from . import __version__

    return {"granjax": __version__, "jax": jax.__version__, "diffrax": diffrax.__version__,
            "optax": optax.__version__, "numpy": np.__version__, "python": platform.python_version()}


def describe_parameters(table):
    from ._parameters import describe

    return describe(table)


def convergence(res):
    """Why the fit stopped and how well it converged (``fit.json``, the console)."""
    from ._calibrate import STOP_REASONS

    reason = res.stop_reason
    return dict({"stop_reason": reason, "message": STOP_REASONS.get(reason, reason),
                 "converged": reason in ("ftol", "xtol", "gtol", "no_improvement"),
                 "iterations": max(len(res.history) - 1, 0)}, **res.diagnostics)


def fit_summary(res, tests, validate=(), settings=None):
    """The ``fit.json`` document of a :class:`~granjax._calibrate.FitResult`."""
    free = list(res.free)
    on_bound = set(res.diagnostics.get("on_bound", ()))
    doc = {
        "law": res.law.name,
        "parameters": {k: dict({"value": res.params[k], "se": res.se[k]},
                               **({"on_bound": True, "se_note": "on a bound: the standard error is meaningless"}
                                  if k in on_bound else {})) for k in free},
        "convergence": convergence(res),
        "fixed": {k: float(v) for k, v in res.params.items() if k not in free},
        "parameter_table": describe_parameters(res.law.parameter_table()),
        "correlation": {"names": free, "matrix": np.asarray(res.correlation).tolist()},
        "loss": res.loss,
        "n_residuals": res.n_residuals,
        "method": res.method,
        "seconds": res.seconds,
        "starts": res.starts,
        "history": res.history,
        "fit": scores(res.law, res.params, tests),
        "tests": [{"id": t.id, "kind": t.kind, "p0": t.p0, "e0": t.e0, "source": t.source} for t in tests],
        "settings": settings or {},
        "versions": _versions(),
    }
    if validate:
        doc["validation"] = scores(res.law, res.params, list(validate))
    return doc


def _curves(law, params, tests):
    """``(test, columns)`` per test, from the batched (vmapped, jitted) group runs."""
    import jax

    from ._calibrate import FIT_OPTIONS, group_trajectories_jit, prepare

    by_id = {}
    for g in prepare(tests):
        tr = group_trajectories_jit(law, params, g, FIT_OPTIONS)
        for i, t in enumerate(g.tests):
            by_id[id(t)] = jax.tree_util.tree_map(lambda a, i=i: a[i], tr).columns()
    return [(t, by_id[id(t)]) for t in tests]


def plot_fit(res, tests, path, title=None, compare=None):
    """Data (dots) vs model (lines): q-eps1, epsv-eps1, q-p, e-ln p (drained/undrained);
    e-sig1 for oedometers. ``compare``: another FitResult drawn dashed."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5))
    (a, b), (c, d) = axes
    curves = _curves(res.law, res.params, tests)
    other = _curves(compare.law, compare.params, tests) if compare is not None else [None] * len(tests)
    for k, ((t, m), o) in enumerate(zip(curves, other)):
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


def plot_stress_dilatancy(res, tests, path):
    """Rowe's plot: s1/s3 against 1 + K = 1 - depsv/deps1 (measured, by differences),
    with the fitted law's line s1/s3 = (1+M)(1+K)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 5))
    kmax = 1.0
    for k, t in enumerate(t for t in tests if t.kind == "drained"):
        x = t.data
        step = max(1, len(x["eps1"]) // 60)
        e1, ev, q = x["eps1"][::step], x["epsv"][::step], x["q"][::step]
        de1 = np.diff(e1)
        ok = de1 > 1e-6
        one_plus_K = 1.0 - np.diff(ev)[ok] / de1[ok]
        ratio = 1.0 + 0.5 * (q[1:] + q[:-1])[ok] / t.p0
        ax.plot(one_plus_K, ratio, ".", ms=3, color=f"C{k % 10}", label=t.id)
        kmax = max(kmax, float(np.percentile(one_plus_K, 99)) if one_plus_K.size else 1.0)
    M = res.params.get("M")
    if M is not None and res.law.name.startswith("evesque"):
        K = np.linspace(0.0, kmax, 50)
        ax.plot(K, (1 + M) * K, "k-", label=f"Rowe, fitted M = {M:.3f}")
    ax.set(xlabel="1 + K = 1 − dεv/dε1", ylabel="σ1/σ3", title="stress-dilatancy (Rowe) plot")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_residuals(res, tests, path):
    from ._calibrate import FIT_OPTIONS, group_model_jit

    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for g in res.groups:
        vals, _ = group_model_jit(res.law, res.params, g, FIT_OPTIONS)
        for i, t in enumerate(g.tests):
            for j, q in enumerate(COMPARED[g.kind][:2]):
                r = (np.asarray(vals[q][i]) - np.asarray(g.data[q][i])) * float(g.weight[q][i]) * np.sqrt(g.x.shape[1])
                axes[j].plot(np.asarray(g.x[i]) * (100 if g.kind != "oedometric" else 1), r, ".-", ms=2, lw=0.5,
                             label=t.id)
                axes[j].set(ylabel=f"weighted residual of {q}", xlabel="control (ε1 [%] or σ1 [kPa])")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(out, res, tests, validate=(), settings=None, compare=None, log=print):
    """Write ``fit.json`` and the plots into the folder ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    doc = fit_summary(res, tests, validate, settings)
    if compare is not None:
        try:
            doc["comparison"] = fit_summary(compare, tests, validate, settings)
        except Exception as exc:  # noqa: BLE001 - the comparison must not lose the main report
            doc["comparison"] = {"law": compare.law.name, "error": str(exc)}
            compare = None
    write_json(doc, out / "fit.json")
    plot_fit(res, tests, out / "fit.png", compare=compare)
    plot_stress_dilatancy(res, tests, out / "stress_dilatancy.png")
    plot_residuals(res, tests, out / "residuals.png")
    if validate:
        plot_fit(res, list(validate), out / "validation.png",
                 title=f"{res.law.name}: predictions (not fitted) against data", compare=compare)
    if log:
        log(f"wrote {out}/ (fit.json, fit.png, stress_dilatancy.png, residuals.png"
            + (", validation.png" if validate else "") + ")")
    return doc
