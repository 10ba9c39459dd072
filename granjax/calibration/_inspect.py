"""``granjax inspect FILE...``: how each lab test was read, before any fit: its kind and
path, initial state, columns, units, what was computed, dropped and left unread, and a
figure of the raw curves of every test, a kind a row."""

from __future__ import annotations

import numpy as np

from .._plot import pyplot, save_figure
from ._labtest import LabTest, describe

#: the raw curves drawn for each kind: (x, y, x label, y label, x log)
PANELS = {
    "drained": (("eps1", "q", "ε1 [%]", "q [kPa]", False), ("eps1", "epsv", "ε1 [%]", "εv [%] (compression +)", False),
                ("p", "q", "p′ [kPa]", "q [kPa]", False)),
    "undrained": (("eps1", "q", "ε1 [%]", "q [kPa]", False), ("p", "q", "p′ [kPa]", "q [kPa]", False)),
    "oedometric": (("sig1", "e", "σ1′ [kPa]", "void ratio e", True), ("sig1", "eps1", "σ1′ [kPa]", "ε1 [%]", True)),
}
PERCENT = {"eps1", "epsv", "eps3"}


def inspection(tests: list[LabTest]) -> str:
    """The text ``granjax inspect`` prints: :func:`describe` of every test."""
    return "\n".join(line for t in tests for line in describe(t))


def plot_raw(tests: list[LabTest], path):
    """The raw curves of ``tests`` (as read: effective stresses, logarithmic strains),
    the panels of :data:`PANELS` for each kind present, one row a kind."""
    plt = pyplot()
    kinds = [k for k in PANELS if any(t.kind == k for t in tests)]
    width = max(len(PANELS[k]) for k in kinds)
    fig, axes = plt.subplots(len(kinds), width, figsize=(4.2 * width, 3.6 * len(kinds)), squeeze=False)
    for row, kind in enumerate(kinds):
        mine = [t for t in tests if t.kind == kind]
        for col in range(width):
            ax = axes[row][col]
            if col >= len(PANELS[kind]):
                ax.set_visible(False)
                continue
            x, y, xl, yl, log = PANELS[kind][col]
            for t in mine:
                if x in t.data and y in t.data:
                    sx = 100.0 if x in PERCENT else 1.0
                    sy = 100.0 if y in PERCENT else 1.0
                    ax.plot(sx * np.asarray(t.data[x]), sy * np.asarray(t.data[y]), lw=1, label=t.id)
            ax.set(xlabel=xl, ylabel=yl, title=f"{kind}: {yl.split(' [')[0]} – {xl.split(' [')[0]}")
            if log:
                ax.set_xscale("log")
            ax.grid(alpha=0.3)
        if axes[row][0].get_legend_handles_labels()[0]:  # (a panel with no curve has no legend)
            axes[row][0].legend(fontsize=7)
    return save_figure(fig, path, dpi=100)
