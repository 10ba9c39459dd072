"""Plots of trajectories: q-eps1, epsv-eps1, q-p, e-ln p (matplotlib, imported lazily)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def pyplot():
    """``matplotlib.pyplot``, imported on first use: importing granjax neither pays for
    matplotlib nor changes the host program's backend (the command line picks Agg)."""
    import matplotlib.pyplot as plt

    return plt


def plot_trajectories(items, path, title=None, lines=()):
    """Four panels for a list of ``(label, columns_dict, style_kwargs)``.

    ``lines``: optional ``(slope, label)`` pairs drawn as ``q = slope p`` in the q-p panel.
    """
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(10, 8))
    (a, b), (c, d) = axes
    pmax, p_all = 1.0, []
    for label, cols, style in items:
        style = dict(style or {})
        a.plot(cols["eps1"] * 100, cols["q"], label=label, **style)
        b.plot(cols["eps1"] * 100, cols["epsv"] * 100, **style)
        c.plot(cols["p"], cols["q"], **style)
        d.plot(cols["p"], cols["e"], **style)
        pmax = max(pmax, float(np.max(cols["p"])))
        p_all.append(np.asarray(cols["p"], dtype=float))
    for slope, label in lines:
        ps = np.array([0.0, pmax])
        c.plot(ps, slope * ps, color="0.5", lw=0.8, ls=":", label=label)
    a.set(xlabel="axial strain ε1 [%]", ylabel="q [kPa]")
    b.set(xlabel="axial strain ε1 [%]", ylabel="volumetric strain εv [%] (compression +)")
    c.set(xlabel="p [kPa]", ylabel="q [kPa]")
    ps = np.concatenate(p_all) if p_all else np.zeros(0)
    ps = ps[np.isfinite(ps) & (ps > 0)]
    if ps.size and ps.max() <= ps.min() * (1 + 1e-9):  # a constant-p path: a decade around p
        d.set_xlim(ps.min() / 10 ** 0.5, ps.max() * 10 ** 0.5)
    d.set(xlabel="p [kPa]", ylabel="void ratio e", xscale="log")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    a.legend(fontsize=8)
    if lines:
        c.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    return save_figure(fig, path, dpi=110)


def save_figure(fig, path, dpi=110) -> Path:
    """Lay ``fig`` out, write it to ``path`` (its folder made) and close it."""
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path


def plot_trajectory(trajectory, path, title=None):
    """Plot one trajectory, one colour per stage."""
    cols = trajectory.columns()
    items = []
    for k in np.unique(cols["stage"]).astype(int):
        sel = cols["stage"] == k
        items.append((f"stage {k}", {c: v[sel] for c, v in cols.items()}, None))
    return plot_trajectories(items, path, title=title)
