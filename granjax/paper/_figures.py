"""The figures of ``granjax paper``, drawn from the curves :func:`._claims.claims`
computed (nothing here runs a model): Fig. 2 (dense undrained samples, the paper's rule
and the ``through`` branch dashed), Fig. 4 (Cam-clay's drained, undrained and oedometric
paths), oedometric K0 against Jaky's 1 - sin phi, and the Hvorslev-Roscoe paths of one
critical state."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._plot import pyplot
from ..laws import critical_specific_volume


def fig2_undrained(plt, d):
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.5))
    colors = {0.70: "C0", 0.75: "C1"}
    for (e0, branch), c in d["curves"].items():
        ls = "-" if branch == "characteristic" else "--"
        ax[0].plot(c["p"], c["q"], ls=ls, color=colors.get(e0, "C2"), label=f"e0 = {e0:.2f}, {branch}")
        ax[1].plot(c["eps1"] * 100, c["q"], ls=ls, color=colors.get(e0, "C2"))
    pmax = ax[0].get_xlim()[1]
    ax[0].plot([0, pmax], [0, d["M2"] * pmax], ":", color="0.4", label="q = M'' p")
    ax[0].set(xlabel="p [kPa]", ylabel="q [kPa]", title="undrained, dense: vertical, then along q = M s3")
    ax[1].set(xlabel="ε1 [%]", ylabel="q [kPa]")
    ax[0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def k0_jaky(plt, d):
    fig, axk = plt.subplots(figsize=(6, 4.5))
    grid = d["phi"]
    axk.plot(grid, d["rowe"], label="Rowe law (Eq. 9 limit)")
    axk.plot(grid, 1 - np.sin(np.deg2rad(grid)), "--", label="Jaky 1 - sin φ")
    axk.plot(list(d["simulated"]), list(d["simulated"].values()), "o", label="simulated, s1 = 100 s1,0")
    axk.set(xlabel="φ [°]", ylabel="K0 = σ3/σ1", title="oedometric K0")
    axk.legend()
    axk.grid(alpha=0.3)
    return fig


def fig4_camclay(plt, d):
    fig, ax4 = plt.subplots(1, 3, figsize=(15, 4.5))
    styles = {"MCC": "-", "OCC": "--"}
    for j, (panel, x, xlabel, title) in enumerate((
            ("drained", "eps1", "ε1 [%]", "(a) drained"),
            ("undrained", "p", "p [kPa]", "(b) undrained, normally consolidated"),
            ("oedometric", "p", "p [kPa]", "(c) oedometric (OCC: none for M < 3/2)"))):
        colours = {}
        for variant, label, c in d[panel]:
            colour = colours.setdefault(label, f"C{len(colours)}")
            xs = c[x] * (100 if x == "eps1" else 1)
            ax4[j].plot(xs, c["q"], ls=styles[variant], color=colour, label=f"{variant} {label}".strip())
        ax4[j].set(xlabel=xlabel, ylabel="q [kPa]", title=title)
        ax4[j].grid(alpha=0.3)
        ax4[j].legend(fontsize=7)
    fig.tight_layout()
    return fig


def hvorslev_roscoe(plt, d):
    """Paths of one critical state in (p, q, v) and in (p, v) with the critical state line."""
    hr, curves, P = d["hr"], d["curves"], d["params"]
    cs = hr["critical_state"]
    colors = {("drained", "dense"): "C0", ("drained", "loose"): "C3", ("undrained", "dense"): "C1",
              ("undrained", "loose"): "C2", ("constant_p", "critical"): "C4"}
    fig = plt.figure(figsize=(12, 5.2))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax = fig.add_subplot(1, 2, 2)
    for path in hr["paths"]:
        c = curves[path["label"]]
        color = colors[(path["kind"], path["side"])]
        label = f"{path['label']} ({path['side']}){'' if path['reaches'] else ', stops'}"
        ax3.plot(c["p"], c["q"], c["v"], color=color, label=label)
        ax.plot(c["p"], c["v"], color=color, label=label)
        ax.plot(c["p"][-1:], c["v"][-1:], "o" if path["reaches"] else "x", color=color, ms=5)
    ax3.scatter([cs["p"]], [cs["q"]], [cs["v"]], color="k", s=30)
    ax3.set(xlabel="p [kPa]", ylabel="q [kPa]", zlabel="v")
    ax3.set_title("paths of one critical state (black)", fontsize=10)
    p = np.geomspace(40.0, 500.0, 50)
    ax.plot(p, critical_specific_volume(P, p), ":", color="0.3", label="critical state line")
    ax.plot([cs["p"]], [cs["v"]], "ko")
    ax.set(xlabel="p [kPa]", ylabel="v", xscale="log",
           title=f"det of arrivals = {hr['arrival_triple_product']:.3f} (0 for one tangent plane)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


FIGURES = {"fig2_undrained.png": fig2_undrained, "k0_jaky.png": k0_jaky, "fig4_camclay.png": fig4_camclay,
           "hvorslev_roscoe.png": hvorslev_roscoe}


def draw(data: dict, out) -> list[str]:
    """Draw each figure of ``data`` (:func:`._claims.claims`) into ``out``; returns the names."""
    plt = pyplot()
    names = []
    for name, d in data.items():
        fig = FIGURES[name](plt, d)
        fig.savefig(Path(out) / name, dpi=110)
        plt.close(fig)
        names.append(name)
    return names
