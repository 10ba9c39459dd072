"""The calibration report's per-test figures and summary table.

Everything here formats what the fits computed (:func:`granjax.write_report`): the
scores of ``fit.json`` (``doc``) and the model curves of each law on each test
(``curves[law_role][test_id]``, also written to ``model_curves.csv``). Nothing here runs a
model.

- :func:`plot_tests`: one small panel per test and compared quantity, grouped by kind
  (``tests_<kind>.png``): data as markers, the fitted law as a line, the comparison law
  dashed, R² of each law in the corner, fitted and predicted tests labelled;
- :func:`plot_stress_dilatancy`: the stress-dilatancy plot per drained test;
- :func:`summary_rows` / :func:`plot_summary`: test, kind, role and R² of each quantity
  for each law, as rows (``summary.csv``) and as a table image (``summary.png``).
"""

from __future__ import annotations

import math

import numpy as np

from ._kinds import COMPARED, TEST_KINDS
from .._plot import pyplot

#: The axis label of each quantity drawn.
_LABEL = {"q": "q [kPa]", "p": "p′ [kPa]", "epsv": "εv [%] (compression +)", "e": "e [-]", "du": "Δu [kPa]",
          "eps1": "ε1 [%]", "sig1": "σ1′ [kPa]"}
#: The panels of each kind, ``(y, x)``: what it is scored on against its control (the
#: kinds' table), then, for undrained tests, the effective stress path and the excess pore
#: pressure (drawn, not scored).
PANELS = {kind: tuple((q, TEST_KINDS[kind].control) for q in qs) + ((("q", "p"), ("du", "eps1"))
                                                                      if kind == "undrained" else ())
          for kind, qs in COMPARED.items()}
#: at most this many panels a row
PANELS_PER_ROW = 4
_PERCENT = {"eps1", "epsv"}


def _scale(name, values):
    return np.asarray(values) * (100.0 if name in _PERCENT else 1.0)


def _column(name, cols):
    """A drawn quantity of a test's data or a model curve: the excess pore pressure of an
    undrained test at constant total cell pressure is ``du = -(s3' - s3'_0)``."""
    if name == "du":
        from ._labtest import principal_stresses

        s3 = principal_stresses(cols)[1]
        return -(s3 - s3[0])
    return np.asarray(cols[name])


def comparison_role(k: int) -> str:
    """The role of a report's ``k``-th comparison law: ``compare``, ``compare2``, ..."""
    return "compare" if k == 0 else f"compare{k + 1}"


def comparison_roles(doc) -> list[str]:
    """The roles of a report's comparison laws, in order."""
    return [comparison_role(k) for k in range(len(doc.get("comparisons", [])))]


def law_doc(doc, role):
    """The ``fit.json`` part of one law of a report: ``main`` or a comparison's role."""
    if role == "main":
        return doc
    roles = comparison_roles(doc)
    return doc["comparisons"][roles.index(role)] if role in roles else {}


def scored_roles(doc) -> list[str]:
    """``main`` and every comparison that was scored (not failed)."""
    return ["main"] + [r for r in comparison_roles(doc) if "fit" in law_doc(doc, r)]


#: line style and colour of each law of a report, by position
STYLES = (("-", "C0"), ("--", "C3"), (":", "C2"), ("-.", "C4"), ("--", "C1"))


def style_of(doc, role):
    return STYLES[(["main"] + comparison_roles(doc)).index(role) % len(STYLES)]


def _r2(doc, role, test_id, q):
    """R² of quantity ``q`` on a test from the stored scores (fit or validation)."""
    for part in ("fit", "validation"):
        d = law_doc(doc, role).get(part, {}).get(test_id)
        if d and q in d:
            return d[q]["R2"]
    return None


def law_labels(doc):
    """``{role: name}`` for the main law and every comparison; a comparison of the same law
    (refitted from its own start) is labelled ``name (comparison)``."""
    main = doc["law"]
    out = {"main": main}
    for role in comparison_roles(doc):
        other = law_doc(doc, role).get("law")
        out[role] = f"{other} (comparison)" if other == main else other
    return out


def _fmt(x):
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"


def plot_tests(doc, tests, roles, curves, out):
    """``tests_<kind>.png`` per kind present; returns the paths written."""
    plt = pyplot()
    paths = []
    for kind in PANELS:
        group = [t for t in tests if t.kind == kind]
        if not group:
            continue
        fig = tests_figure(doc, kind, group, roles, curves)
        path = out / f"tests_{kind}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def tests_figure(doc, kind, group, roles, curves):
    """The figure of one kind's tests: :data:`PANELS` per test, at most
    :data:`PANELS_PER_ROW` panels a row."""
    plt = pyplot()
    laws = law_labels(doc)
    panels = PANELS[kind]
    per_row = max(1, PANELS_PER_ROW // len(panels))
    ncols = len(panels) * min(per_row, len(group)) if len(panels) > 1 else min(PANELS_PER_ROW, len(group))
    nrows = math.ceil(len(group) / per_row)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.1 * ncols, 2.6 * nrows), squeeze=False)
    for ax in axes.flat:
        ax.set_visible(False)
    for k, t in enumerate(group):
        for j, (q, x) in enumerate(panels):
            ax = axes[k // per_row, (k % per_row) * len(panels) + j]
            ax.set_visible(True)
            if q in t.data or q == "du":
                step = max(1, len(t.data[x]) // 80)
                ax.plot(_scale(x, _column(x, t.data)[::step]), _scale(q, _column(q, t.data)[::step]), "o",
                        ms=2.2, mfc="none", color="0.35", label="data")
            band = curves.get("band", {}).get(t.id, {}).get(q)
            if band is not None and x == TEST_KINDS[kind].control:
                bx = _scale(x, np.asarray(curves["band"][t.id]["x"]))
                color = style_of(doc, "main")[1]
                ax.fill_between(bx, *(_scale(q, np.asarray(v)) for v in band["predictive"]), color=color,
                                alpha=0.12, lw=0, label="90 % band, model + noise")
                ax.fill_between(bx, *(_scale(q, np.asarray(v)) for v in band["model"]), color=color, alpha=0.3,
                                lw=0, label="90 % band, model")
            for role in laws:
                c = curves.get(role, {}).get(t.id)
                if c is not None:
                    style, color = style_of(doc, role)
                    ax.plot(_scale(x, _column(x, c)), _scale(q, _column(q, c)), style, lw=1.3, color=color,
                            label=laws[role])
            if x == TEST_KINDS[kind].control and q in COMPARED[kind]:  # a scored panel
                text = "\n".join(f"{laws[r]}: R² {_fmt(_r2(doc, r, t.id, q))}" for r in laws
                                 if r == "main" or t.id in curves.get(r, {}))
                ax.text(0.97, 0.04 if q != "epsv" else 0.96, text, transform=ax.transAxes, fontsize=6.5,
                        ha="right", va="bottom" if q != "epsv" else "top",
                        bbox=dict(boxstyle="round", fc="white", ec="0.8", alpha=0.85))
            elif (q, x) == ("q", "p"):
                _critical_lines(ax, doc)
            start = f"e0 = {t.e0:.3f}" if kind == "oedometric" else f"p0 = {t.p0:.0f} kPa, e0 = {t.e0:.3f}"
            ax.set_title(f"{t.id} ({roles.get(t.id, 'fitted')}), {start}", fontsize=7.5)
            ax.set_xlabel(_LABEL[x], fontsize=7)
            ax.set_ylabel(_LABEL[q], fontsize=7)
            if x == "sig1":
                ax.set_xscale("log")
            ax.tick_params(labelsize=6.5)
            ax.grid(alpha=0.3)
    first = next(ax for ax in axes.flat if ax.get_visible())
    first.legend(fontsize=6.5, loc="upper left")
    fig.suptitle(f"{kind} tests: data (markers), " + ", ".join(
        f"{laws[r]} ({'line' if style_of(doc, r)[0] == '-' else style_of(doc, r)[0]})" for r in laws), fontsize=10)
    fig.tight_layout()
    return fig


def _critical_lines(ax, doc):
    """The main law's critical state lines ``q = M_c p`` (compression) and ``q = -M_e p``
    (extension) in a q–p′ panel, from ``fit.json``'s ``friction`` (the fit's parameters)."""
    f = doc.get("friction", {})
    if not f:
        return
    lo, hi = ax.get_xlim()
    ps = np.array([0.0, hi])
    ymin, ymax = ax.get_ylim()
    ys = np.concatenate([np.asarray(line.get_ydata(), dtype=float) for line in ax.get_lines()] or [np.zeros(1)])
    top, bottom = max(float(np.max(ys)), 0.0), min(float(np.min(ys)), 0.0)
    if top > 0.1 * -bottom and f.get("M_compression") is not None:  # compression drawn
        ax.plot(ps, f["M_compression"] * ps, ":", color="k", lw=0.8, label="critical state line")
    if -bottom > 0.1 * top and f.get("M_extension") is not None:  # extension drawn
        ax.plot(ps, -f["M_extension"] * ps, ":", color="k", lw=0.8)
    ax.set_xlim(lo, hi)
    ax.set_ylim(ymin, ymax)


def plot_critical_state(doc, tests, roles, curves, path):
    """Every shear test in q–p′ and e–log p′ (data markers, the main law's curves), with the
    fitted critical state: the lines ``q = M_c p`` and ``q = -M_e p``, and ``e_cs(p)``
    where the law has one (``fit.json``'s ``friction``)."""
    shear = [t for t in tests if t.kind != "oedometric"]
    if not shear:
        return None
    plt = pyplot()
    fig = critical_state_figure(doc, shear, roles, curves)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def critical_state_figure(doc, shear, roles, curves):
    """The figure of :func:`plot_critical_state`."""
    from ._labtest import specific_volume

    plt = pyplot()
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    style, color = style_of(doc, "main")
    for k, t in enumerate(shear):
        col = f"C{k % 10}"
        step = max(1, t.n // 80)
        a.plot(t.data["p"][::step], t.data["q"][::step], "o", ms=2, mfc="none", color=col,
               label=f"{t.id} ({roles.get(t.id, 'fitted')})")
        b.plot(t.data["p"][::step], specific_volume(t)[::step] - 1.0, "o", ms=2, mfc="none", color=col)
        c = curves.get("main", {}).get(t.id)
        if c is not None:
            a.plot(c["p"], c["q"], style, lw=1, color=col)
            b.plot(c["p"], c["e"], style, lw=1, color=col)
    _critical_lines(a, doc)
    csl = doc.get("friction", {}).get("csl")
    if csl:
        b.plot(csl["p"], csl["e"], ":", color="k", lw=1.2, label="critical state line")
        b.legend(fontsize=7)
    a.set(xlabel=_LABEL["p"], ylabel=_LABEL["q"], title="effective stress paths and the critical state line")
    b.set(xlabel=_LABEL["p"], ylabel="void ratio e", xscale="log", title="e – log p′")
    for ax in (a, b):
        ax.grid(alpha=0.3)
    a.legend(fontsize=6, ncol=2)
    fig.suptitle(f"{doc['law']}: data (markers), model (lines), critical state (dotted)", fontsize=10)
    fig.tight_layout()
    return fig


def dilatancy_points(eps1, epsv, q, p0, n=60):
    """``(1 + K, s1/s3)`` by differences along a drained test at constant ``s3 = p0``:
    ``1 + K = 1 - depsv/deps1``, ``s1/s3 = 1 + q/s3``."""
    step = max(1, len(eps1) // n)
    e1, ev, qq = np.asarray(eps1)[::step], np.asarray(epsv)[::step], np.asarray(q)[::step]
    de1 = np.diff(e1)
    ok = de1 > 1e-6
    return 1.0 - np.diff(ev)[ok] / de1[ok], 1.0 + 0.5 * (qq[1:] + qq[:-1])[ok] / p0


def plot_stress_dilatancy(doc, tests, roles, curves, path, M=None):
    """Per drained test: data and model(s) in Rowe's plot, with the line ``(1+M)(1+K)``."""
    plt = pyplot()
    group = [t for t in tests if t.kind == "drained" and "epsv" in t.data]
    if not group:
        return None
    ncols = min(4, len(group))
    nrows = math.ceil(len(group) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.1 * ncols, 2.8 * nrows), squeeze=False)
    for ax in axes.flat:
        ax.set_visible(False)
    laws = law_labels(doc)
    for k, t in enumerate(group):
        ax = axes[k // ncols, k % ncols]
        ax.set_visible(True)
        K, r = dilatancy_points(t.data["eps1"], t.data["epsv"], t.data["q"], t.p0)
        ax.plot(K, r, "o", ms=2.2, mfc="none", color="0.35", label="data")
        kmax = float(np.percentile(K, 99)) if K.size else 1.0
        for role in laws:
            c = curves.get(role, {}).get(t.id)
            if c is not None:
                Km, rm = dilatancy_points(c["eps1"], c["epsv"], c["q"], t.p0, n=200)
                style, color = style_of(doc, role)
                ax.plot(Km, rm, style, lw=1.2, color=color, label=laws[role])
        if M is not None:
            KK = np.linspace(0.0, max(kmax, 1.0), 20)
            ax.plot(KK, (1 + M) * KK, ":", color="k", lw=0.9, label=f"(1+M)(1+K), M = {M:.3f}")
        ax.set_title(f"{t.id} ({roles.get(t.id, 'fitted')}), p0 = {t.p0:.0f} kPa, e0 = {t.e0:.3f}", fontsize=7.5)
        ax.set_xlabel("1 + K = 1 − dεv/dε1 [-]", fontsize=7)
        ax.set_ylabel("σ1/σ3 [-]", fontsize=7)
        ax.tick_params(labelsize=6.5)
        ax.grid(alpha=0.3)
    next(ax for ax in axes.flat if ax.get_visible()).legend(fontsize=6, loc="lower right")
    fig.suptitle("stress-dilatancy (Rowe) plot per drained test", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def summary_rows(doc, tests, roles):
    """One row per test: id, kind, role, then ``R2 <quantity> [<law>]`` for each compared
    quantity and each law (``None`` where a law was not scored)."""
    names = law_labels(doc)
    laws = [(role, names[role]) for role in scored_roles(doc)]
    coverage = doc.get("uncertainty", {}).get("coverage")
    rows = []
    for t in tests:
        row = {"test": t.id, "kind": t.kind, "role": roles.get(t.id, "fitted")}
        for q in COMPARED[t.kind]:
            for role, name in laws:
                row[f"R2 {q} [{name}]"] = _r2(doc, role, t.id, q)
        if coverage is not None:
            row["coverage 90 %"] = coverage.get(t.id)
        rows.append(row)
    return rows


def columns_of(rows):
    cols = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    return cols


def plot_summary(rows, path, title=""):
    """The summary table as an image (negative R² in red)."""
    plt = pyplot()
    cols = columns_of(rows)
    cells = [[r.get(c) if c in ("test", "kind", "role") else _fmt(r.get(c)) for c in cols] for r in rows]
    fig, ax = plt.subplots(figsize=(min(1.25 * len(cols) + 1.0, 16), 0.28 * len(rows) + 1.0))
    ax.axis("off")
    table = ax.table(cellText=cells, colLabels=cols, loc="center", cellLoc="center")
    table.auto_set_font_size(False)
    table.set_fontsize(7)
    table.scale(1.0, 1.25)
    for (i, j), cell in table.get_celld().items():
        if i == 0:
            cell.set_facecolor("0.9")
        elif cols[j].startswith("R2"):
            v = rows[i - 1].get(cols[j])
            if v is not None and not math.isnan(v) and v < 0:
                cell.get_text().set_color("C3")
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
