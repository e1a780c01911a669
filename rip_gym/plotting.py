"""Layer 0: trajectory plots in the layout of Jung & Wen's figures.

[`plot_trajectory`][rip_gym.plotting.plot_trajectory] stacks the four states and the torque over a shared time
axis, optionally with further runs (e.g. experiments over a simulation) overlaid.

The figure is drawn on a `matplotlib.figure.Figure` with its own Agg canvas,
not through ``pyplot``: no backend is selected and no global matplotlib state is
touched, so importing or calling this module never disturbs an interactive session
or a notebook, and it works without a display.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Sequence

import numpy as np

from rip_gym.files import atomic_open

__all__ = ["plot_trajectory", "FIGSIZE", "DPI"]

FIGSIZE: tuple[float, float] = (7.0, 9.0)
"""Figure size in inches; the PNG is ``FIGSIZE * DPI`` pixels (700 × 900)."""
DPI: int = 100

_MAIN_LABEL = "simulation"
_MAIN_STYLE = {"color": "k", "linestyle": "-", "linewidth": 1.2}
_OVERLAY_STYLES = [
    {"color": "tab:red", "linestyle": "--", "linewidth": 1.0},
    {"color": "tab:blue", "linestyle": "-.", "linewidth": 1.0},
    {"color": "tab:green", "linestyle": ":", "linewidth": 1.3},
    {"color": "tab:orange", "linestyle": (0, (5, 1, 1, 1, 1, 1)), "linewidth": 1.0},
    {"color": "tab:purple", "linestyle": (0, (3, 1)), "linewidth": 1.0},
]
_YLABELS = (
    "x1, arm\n(deg)",
    "x2, pendulum\n(deg)",
    "x3, arm rate\n(rad/sec)",
    "x4, pendulum\nrate (rad/sec)",
    "u, torque\n(N-m)",
)


def _series(
    name: str, t: object, states: object, torque: object
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validate one run and return it as float arrays; name says which run failed."""
    t_arr = np.asarray(t, dtype=float)
    x_arr = np.asarray(states, dtype=float)
    u_arr = np.asarray(torque, dtype=float)
    n = t_arr.shape[0] if t_arr.ndim == 1 else None
    ok = (
        n is not None
        and n >= 1
        and x_arr.shape == (n, 4)
        and u_arr.shape == (n,)
    )
    if not ok:
        raise ValueError(
            f"{name}: expected t of shape (n,), states of shape (n, 4) and torque of "
            f"shape (n,) with the same n >= 1; got t {t_arr.shape}, states {x_arr.shape}, "
            f"torque {u_arr.shape}"
        )
    return t_arr, x_arr, u_arr


def _columns(states: np.ndarray, torque: np.ndarray) -> list[np.ndarray]:
    # The paper plots the angles in degrees but the rates in rad/s.
    return [
        np.degrees(states[:, 0]),
        np.degrees(states[:, 1]),
        states[:, 2],
        states[:, 3],
        torque,
    ]


def _references(lo: float, hi: float) -> list[tuple[float, str]]:
    """(angle in degrees, line style) of every hanging ("--") and upright ("-") angle in [lo, hi]."""
    turns = range(int(np.floor((lo - 90.0) / 360.0)), int(np.ceil((hi + 90.0) / 360.0)) + 1)
    levels = [(k * 360.0 + base, style) for k in turns for base, style in ((-90.0, "--"), (90.0, "-"))]
    return [(level, style) for level, style in levels if lo <= level <= hi]


def plot_trajectory(
    t: np.ndarray,
    states: np.ndarray,
    torque: np.ndarray,
    path: str | os.PathLike[str],
    title: str | None = None,
    overlays: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray]] = (),
) -> pathlib.Path:
    """Plot a run as in the paper's figures and save it as a PNG, atomically.

    Five stacked panels share the time axis, labelled with the paper's names and
    what they are: x1 = θ1 the arm (deg), x2 = θ2 the pendulum (deg, with a dashed
    line at every hanging angle −90° + k·360° and a solid one at every upright
    +90° + k·360° in the plotted range, so a pendulum caught a turn over, at −270°,
    is seen upright too), x3 = θ̇1 (rad/s), x4 = θ̇2 (rad/s) and u (N·m).

    Parameters
    ----------
    t : np.ndarray
        Times (s), shape (n,).
    states : np.ndarray
        (θ1, θ2, θ̇1, θ̇2) in rad and rad/s, shape (n, 4).
    torque : np.ndarray
        Motor torque (N·m), shape (n,).
    path : str or os.PathLike
        Output PNG file; missing parent folders are made.
    title : str, optional
        Figure title.
    overlays : sequence of (label, t, states, torque)
        Further runs, each with its own n, drawn in other colours and line styles.
        When there are any, a legend names them and the main run ("simulation").

    Returns
    -------
    pathlib.Path
        The written path. The image is ``FIGSIZE * DPI`` pixels.

    Raises
    ------
    ValueError
        If the shapes of a run disagree with the above, naming the run.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MultipleLocator

    runs = [(_MAIN_LABEL, *_series("main run", t, states, torque))]
    for i, overlay in enumerate(overlays):
        if len(overlay) != 4:
            raise ValueError(f"overlays[{i}] must be (label, t, states, torque), got {len(overlay)} items")
        label, *data = overlay
        runs.append((str(label), *_series(f"overlays[{i}] ({label!r})", *data)))

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)

    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(_YLABELS), 1, sharex=True)
    styles = [_MAIN_STYLE] + [_OVERLAY_STYLES[i % len(_OVERLAY_STYLES)] for i in range(len(runs) - 1)]
    # The main run goes on top so that it stays visible where runs coincide.
    for k, ((label, t_r, x_r, u_r), style) in enumerate(zip(runs, styles)):
        for ax, column in zip(axes, _columns(x_r, u_r)):
            ax.plot(t_r, column, label=label, zorder=3 if k == 0 else 2, **style)

    for ax, ylabel in zip(axes, _YLABELS):
        ax.set_ylabel(ylabel)
        ax.grid(True, linewidth=0.4, alpha=0.5)
    lo, hi = axes[1].get_ylim()
    for level, style in _references(lo, hi):
        axes[1].axhline(level, color="0.45", linestyle=style, linewidth=0.8, zorder=1)
    axes[1].set_ylim(lo, hi)
    # Ticks every 90° mark hanging and upright, as long as that leaves a few ticks.
    if (hi - lo) / 90.0 <= 8:
        axes[1].yaxis.set_major_locator(MultipleLocator(90.0))
    axes[-1].set_xlabel("time (sec)")
    t_min = min(float(r[1].min()) for r in runs)
    t_max = max(float(r[1].max()) for r in runs)
    if t_max > t_min:
        axes[-1].set_xlim(t_min, t_max)
    if len(runs) > 1:
        axes[0].legend(loc="best", fontsize="small")
    if title:
        fig.suptitle(title)

    with atomic_open(path) as fh:
        fig.savefig(fh, format="png", dpi=DPI)
    return path
