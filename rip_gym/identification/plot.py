"""Layer 5, identification: the plot of a fit, measured against re-simulated angles on the held-out windows.

Drawn on a `matplotlib.figure.Figure` with its own Agg canvas, as
``rip_gym.plotting`` does, so no pyplot state is touched.
"""

from __future__ import annotations

import pathlib

import numpy as np

from rip_gym.files import atomic_open
from rip_gym.identification.fit import Identification

__all__ = ["plot_fit"]


def plot_fit(ident: Identification, path: str | pathlib.Path, title: str | None = None) -> pathlib.Path:
    """Save a PNG of θ1, θ2 (deg) and u (N·m) over the held-out windows of `ident`.

    Each window is simulated freely from its own initial state, so the simulated
    curve restarts at every window boundary (dotted lines); the legend gives the fit.

    Raises
    ------
    ValueError
        If `ident` has no held-out windows.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not ident.validation:
        raise ValueError("nothing to plot: the identification has no held-out windows (holdout = 0)")
    fig = Figure(figsize=(8.0, 6.5), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 1, sharex=True)
    offset, labels = 0.0, ("measured", "re-simulated")
    for window in ident.validation:
        t = window.t - window.t[0] + offset
        for j, ax in enumerate(axes[:2]):
            ax.plot(t, np.degrees(window.measured[:, j]), color="k", linewidth=1.0, label=labels[0])
            ax.plot(t, np.degrees(window.simulated[:, j]), color="tab:red", linestyle="--", linewidth=1.0,
                    label=labels[1])  # fmt: skip
        axes[2].plot(t, window.u, color="tab:blue", linewidth=0.8)
        for ax in axes:
            ax.axvline(offset, color="0.6", linestyle=":", linewidth=0.8)
        offset, labels = t[-1] + (t[1] - t[0]), ("_", "_")
    fit = ident.fit
    for ax, name, ylabel in zip(axes, ("theta1", "theta2"), ("θ1 (deg)", "θ2 (deg)")):
        ax.set_ylabel(ylabel)
        ax.legend(
            loc="upper right", fontsize=8, title=f"fit {fit[name]:.1f} %" if fit[name] is not None else None
        )
    axes[2].set_ylabel("u (N·m)")
    axes[2].set_xlabel(f"time in the held-out windows of {fit['window_s']:g} s (s)")
    for ax in axes:
        ax.grid(True, linewidth=0.4, alpha=0.5)
    if title:
        fig.suptitle(title)
    path = pathlib.Path(path)
    with atomic_open(path) as fh:
        fig.savefig(fh, format="png")
    return path
