"""``granjax paper``: the paper's checkable content regenerated from the code.

Writes ``claims.json`` (claim, what the paper states, what granjax computes, the
expected value, tolerance, pass/fail, the tests that compute the same thing, and a note
for the three places where the printed paper slips), ``comparison.json`` (the appendix's
incremental model vs Cam-clay, path by path, as numbers) and the figures:
``fig2_undrained.png``, ``fig4_camclay.png``, ``k0_jaky.png``, ``hvorslev_roscoe.png``.

The claims are data (:data:`~._table.CLAIMS`, one row each with its computation); the
simulations they share run once (:class:`~._runs.Runs`). The Evesque law uses Rowe's
``M = 2`` (phi = 30°), whose triaxial critical ratio is ``M'' = 3M/(3+M) = 1.2``: the
Cam-clay models use ``M = 1.2``, so both describe the same critical state.
"""

from __future__ import annotations

import time
from pathlib import Path

from .._io import write_json
from .._runtime import release_if_near_map_limit
from ._runs import Runs
from ._table import CLAIMS, VERDICTS


def verdict_counts(rows) -> dict:
    """How many rows of each verdict, and how many of granjax's checks passed."""
    out = {v: sum(r["verdict"] == v for r in rows) for v in VERDICTS}
    out["checks_passed"] = sum(r["passed"] for r in rows)
    out["checks"] = len(rows)
    return out


def claims(log=print):
    """Every claim recomputed: ``(rows, comparison, hvorslev, figure_data)``.

    ``rows``: one dict per claim (``claims.json``); ``comparison``: the appendix's
    incremental model against Cam-clay, path by path; ``hvorslev``: the Hvorslev-Roscoe
    analysis; ``figure_data``: the curves the figures draw (:mod:`._figures`), from the
    same runs."""
    t_start = time.perf_counter()

    def lap(what):
        log(f"  [{time.perf_counter() - t_start:6.1f} s] {what}")
        release_if_near_map_limit()  # many programs in one process

    runs, rows = Runs(), []
    for i, c in enumerate(CLAIMS):
        rows.append(c.row(runs))
        if i + 1 == len(CLAIMS) or CLAIMS[i + 1].section != c.section:
            lap(c.section)
    comparison = runs.comparison()
    lap("comparison")
    return rows, comparison, runs.hvorslev[0], runs.figure_data()


def paper(outdir="granjax-paper", log=print):
    """Run every claim, write ``claims.json``, ``comparison.json`` and the figures."""
    from ._figures import draw

    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    rows, comparison, hr, data = claims(log=log)
    figs = draw(data, out)
    counts = verdict_counts(rows)
    write_json({"claims": rows, "all_passed": all(r["passed"] for r in rows), "counts": counts,
                "verdicts": VERDICTS}, out / "claims.json")
    write_json({"comparison": comparison, "hvorslev_roscoe": hr}, out / "comparison.json")
    w = max(len(r["id"]) for r in rows)
    log(f"{'claim':<{w}}  {'expected':>12}  {'computed':>14}  {'tol':>7}  check  paper's claim")
    for r in rows:
        log(f"{r['id']:<{w}}  {r['expected']:12.6g}  {r['computed']:14.8g}  {r['tolerance']:7.0e}  "
            f"{'pass ' if r['passed'] else 'FAIL '}  {r['verdict'].replace('_', ' ')}")
        if r["note"]:
            log(f"{'':<{w}}  {r['note']}")
    log("\nincremental model vs Cam-clay:")
    for c in comparison:
        log("  " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in c.items()))
    log(f"\ngranjax's checks: {counts['checks_passed']} of {counts['checks']} passed. The paper's claims: "
        f"{counts['reproduced']} reproduced, {counts['corrected']} reproduced after a correction, "
        f"{counts['not_reproduced']} not reproduced; {counts['extension']} row(s) on granjax's extension.")
    log(f"wrote {out}/ (claims.json, comparison.json, {', '.join(figs)})")
    return rows
