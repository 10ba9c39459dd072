"""``report.html``: one page with the fit's parameters, convergence, the summary table and
the figures, formatted from ``fit.json``'s document (nothing is computed here)."""

from __future__ import annotations

import html
import math
from pathlib import Path


def _num(x, fmt="{:.4g}"):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return fmt.format(x) if isinstance(x, (int, float)) else html.escape(str(x))


def _table(header, rows, negative_red=()):
    out = ["<table><thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr></thead><tbody>"]
    for r in rows:
        cells = []
        for h, v in zip(header, r):
            cls = ' class="neg"' if h in negative_red and isinstance(v, float) and v < 0 else ""
            cells.append(f"<td{cls}>{_num(v, '{:.3f}') if h in negative_red else _num(v)}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</tbody></table>")
    return "\n".join(out)


def _parameters(doc, main=True):
    """The parameter table; ``main``: the recipe's law, whose start the settings record
    (a comparison law starts from its own)."""
    meaning = {r["name"]: r for r in doc.get("parameter_table", [])}
    start = doc.get("settings", {}).get("start", {}) if main else {}
    true = doc.get("settings", {}).get("true", {}) if main else {}
    rows = []
    for k, v in doc["parameters"].items():
        t = meaning.get(k, {})
        flag = v.get("se_note", "")
        s = start.get(k, {})
        rows.append([k, v["value"], v["se"]] + ([true.get(k)] if true else []) + [
            t.get("unit", ""), s.get("value"), s.get("from", ""), str(t.get("bounds", "")), flag, t.get("meaning", "")])
    for k, v in doc.get("fixed", {}).items():
        t = meaning.get(k, {})
        rows.append([k, v, None] + ([true.get(k)] if true else []) + [
            t.get("unit", ""), None, "", "fixed", "", t.get("meaning", "")])
    header = ["parameter", "value", "standard error"] + (["true (made the data)"] if true else []) + [
        "unit", "start", "start from", "bounds", "note", "meaning"]
    return _table(header, rows)


def _friction(doc):
    """The critical state in triaxial terms and each shear test's peak friction angle."""
    f = doc.get("friction", {})
    if not f:
        return ""
    out = []
    if "phi_cs" in f:
        out.append(f"<p>critical state: φ′<sub>cs</sub> = {_num(f['phi_cs'], '{:.2f}')}°, q/p′ = "
                   f"{_num(f['M_compression'], '{:.3f}')} in compression, −{_num(f['M_extension'], '{:.3f}')} in "
                   "extension</p>")
    if f.get("peak_phi"):
        rows = [[tid, d["data"], d["model"]] for tid, d in f["peak_phi"].items()]
        out.append(_table(["test", "peak φ′ data [°]", "peak φ′ model [°]"], rows))
    return "\n".join(out)


def _uncertainty(doc):
    """The uncertainty's parameter intervals, noise levels and coverage (where one was asked)."""
    u = doc.get("uncertainty")
    if not u:
        return []
    nuts = u["method"] == "nuts"
    how = (f"{u['draws']} draws of {u['chains']} NUTS chains ({u['warmup']} warm-up steps each, "
           f"{_num(u['integration_steps'], '{:.1f}')} integration steps a draw, {u['divergences']} divergences), "
           f"{u['samples']} of them run over the tests"
           + (f"; its time budget of {u['budget_s']:g} s ended the sampling before every step asked for"
              if u.get("stopped_by_budget") else "") if nuts else
           f"{u['samples']} samples of the Gaussian at the optimum in the fit's coordinates, mapped back "
           "through the bounds")
    out = [f"<h2>Uncertainty ({html.escape(u['method'])})</h2>"
           f"<p>{how} ({u['failed_samples']} inadmissible or failed, left out); intervals and bands "
           f"{html.escape(u['band'])}. Bands in the per-kind figures and in <a href='bands.csv'>bands.csv</a>.</p>"]
    rows = [[k, doc["parameters"].get(k, {}).get("value"), v["mean"], v["sd"], v["q05"], v["q95"]]
            + ([v["rhat"], v["ess"]] if nuts else []) for k, v in u["parameters"].items()]
    out.append(_table(["parameter", "fitted", "mean", "sd", "5 %", "95 %"] + (["R-hat", "ESS"] if nuts else []),
                      rows))
    if nuts:
        rows = []
        for k, c in u["laplace_comparison"].items():
            shift, ratio = c["mean_shift_in_sd"], c["sd_ratio"]
            far = shift is not None and (abs(shift) > 0.5 or not 0.67 <= ratio <= 1.5)
            rows.append([k, c["laplace_mean"], c["laplace_sd"], shift, ratio, "disagrees" if far else ""])
        out.append("<p>against the Laplace level (the Gaussian at the optimum): the sampled mean's shift in "
                   "the Gaussian's sd and the ratio of the sds; a shift over 0.5 sd or a ratio outside "
                   "0.67–1.5 is marked:</p>")
        out.append(_table(["parameter", "Laplace mean", "Laplace sd", "mean shift [sd]", "sd ratio", ""], rows))
    rows = [[kind, q, 100 * d["sigma"], d["from"]] for kind, qs in u["noise"].items() for q, d in qs.items()]
    out.append("<p>noise levels (percent of each test's scale of the quantity), estimated with the parameters; "
               "a kind never fitted borrows one:</p>")
    out.append(_table(["kind", "quantity", "noise [%]", "from"], rows))
    if u.get("coverage_predicted"):
        out.append("<p>coverage of the predicted tests (median fraction of measured points inside the 90 % "
                   "band of model + noise; 0.9 where the model and its noise are right): " + ", ".join(
                       f"{html.escape(k)} {_num(v, '{:.2f}')}" for k, v in u["coverage_predicted"].items()) + "</p>")
    return out


def _convergence(doc):
    c = doc.get("convergence", {})
    items = [("law", doc["law"]), ("loss", _num(doc.get("loss"), "{:.6e}")), ("stop reason", c.get("stop_reason")),
             ("", c.get("message")), ("steps", c.get("iterations")), ("|Jᵀr|", _num(c.get("grad_norm"), "{:.2e}")),
             ("cond(JᵀJ)", _num(c.get("cond_JtJ"), "{:.2e}")), ("residuals", doc.get("n_residuals")),
             ("seconds", _num(doc.get("seconds"), "{:.1f}"))]
    return "<ul>" + "".join(f"<li><b>{html.escape(str(k))}</b> {html.escape(str(v))}</li>" for k, v in items if v is not None) + "</ul>"


def _cross_kind(doc):
    """The cross-kind validation table (and the protocol's, when it ran), and the oedometer rule."""
    from ._kinds import table_entries

    ck = doc.get("cross_kind", {})
    out = ["<h2>Across kinds</h2><p>median and worst R² per kind and quantity, for the tests each law was "
           "fitted to and for those it predicted (never fitted). " + html.escape(doc.get("oedometer_rule", "")) + ".</p>"]
    rows = [[law, role, kind, q, d["median"], d["worst"], d["n"]]
            for law, role, kind, q, d in table_entries(ck.get("table", {}))]
    out.append(_table(["law", "tests", "kind", "quantity", "median R²", "worst R²", "n"], rows,
                      negative_red=("median R²", "worst R²")))
    protocol = ck.get("protocol")
    if protocol:
        out.append("<h3>The cross-kind protocol</h3><p>each law fitted on the kinds of each row, the rest "
                   "predicted (<code>granjax calibrate --cross-kind</code>).</p>")
        prow = [[r["protocol"], r["law"], r["role"], r["kind"], r["quantity"], r["median"], r["worst"], r["n"],
                 r.get("converged"), ", ".join(r.get("not_informed", ()))] for r in protocol]
        out.append(_table(["fitted on", "law", "tests", "kind", "quantity", "median R²", "worst R²", "n",
                           "converged", "not informed (held at the start)"], prow,
                          negative_red=("median R²", "worst R²")))
    return out


def write_html(path, doc, rows, figures=()):
    """Write the page; ``rows``: :func:`granjax.calibration._figures.summary_rows`; ``figures``: image
    files beside it, shown in order."""
    from ._figures import columns_of

    cols = columns_of(rows)
    r2 = [c for c in cols if c.startswith("R2")]
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>granjax calibration: {html.escape(doc['law'])}</title>",
        "<style>body{font-family:sans-serif;max-width:1200px;margin:auto;padding:1em}"
        "table{border-collapse:collapse;font-size:13px;margin:0.5em 0}"
        "th,td{border:1px solid #ccc;padding:2px 6px;text-align:right}th{background:#eee}"
        "td.neg{color:#c00}img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}</style></head><body>",
        f"<h1>{html.escape(doc.get('settings', {}).get('title') or 'granjax calibration')}</h1>",
        f"<p>law <b>{html.escape(doc['law'])}</b>, granjax {html.escape(str(doc.get('versions', {}).get('granjax')))}; "
        f"source {html.escape(str(doc.get('settings', {}).get('source', '')))}</p>",
        "<h2>Convergence</h2>", _convergence(doc),
        "<h2>Parameters</h2>", _parameters(doc), _friction(doc),
        *_uncertainty(doc),
    ]
    for comp in doc.get("comparisons", []):
        if "fit" in comp:
            parts += [f"<h2>Comparison: {html.escape(comp['law'])}</h2>", _convergence(comp), _parameters(comp, main=False)]
        else:
            parts += [f"<h2>Comparison: {html.escape(comp['law'])}</h2><p>failed: "
                      f"{html.escape(comp.get('error', ''))}</p>"]
    parts += _cross_kind(doc)
    parts += ["<h2>R² per test</h2><p>fitted tests were fitted; predicted ones were not. "
              "Also in <a href='summary.csv'>summary.csv</a>; model curves in "
              "<a href='model_curves.csv'>model_curves.csv</a>, everything in <a href='fit.json'>fit.json</a>.</p>",
              _table(cols, [[r.get(c) for c in cols] for r in rows], negative_red=r2)]
    parts += ["<h2>Figures</h2>"] + [f"<h3>{html.escape(f)}</h3><img src='{html.escape(f)}' alt='{html.escape(f)}'>"
                                     for f in figures]
    parts.append("</body></html>")
    Path(path).write_text("\n".join(parts), encoding="utf-8")
    return path
