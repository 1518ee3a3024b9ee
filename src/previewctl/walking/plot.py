"""Figures of a generated walk (matplotlib, drawn off-screen).

* :func:`plot_timeseries`: the ZMP reference, the ZMP and the CoM over time
  for x and y, and the ZMP's margin to the edge of the support polygon;
* :func:`plot_top_view`: the footprints seen from above with the ZMP and CoM
  paths;
* :func:`save_figures`: both as PNG files.

As :mod:`previewctl.plots`: ``fig=`` (the time series) or ``ax=`` (the top
view) draws into yours; otherwise a new ``pyplot`` figure (``plt.show()``
shows it). :func:`save_figures` builds its figures on the Agg canvas without
``pyplot``, so writing files opens no window and leaves no open figure.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._atomic import savefig
from .generator import WalkResult

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["plot_timeseries", "plot_top_view", "save_figures"]

#: colours: reference, ZMP, CoM, left foot, right foot, double support
COLORS = {
    "ref": "0.35",
    "zmp": "tab:red",
    "com": "tab:blue",
    "left": "tab:green",
    "right": "tab:purple",
    "double": "0.92",
}


def _figure(figsize: tuple[float, float], managed: bool = True) -> Figure:
    from ..plots import new_figure

    return new_figure(figsize=figsize, managed=managed)


def _title(walk: WalkResult) -> str:
    kind = "LQ" if walk.controller.gamma is None else f"H-infinity, gamma = {walk.controller.gamma:g}"
    mismatch = f", plant zc = {walk.zc_true:g} m" if walk.zc_true != walk.zc else ""
    return (
        f"ZMP preview control ({kind}): zc = {walk.zc:g} m{mismatch}, dt = {walk.dt * 1e3:g} ms, "
        f"preview {walk.preview:g} s"
    )


def _shade_double_support(ax: Any, walk: WalkResult) -> None:
    label: str | None = "both feet on the floor"
    for ph in walk.plan.phases:
        if ph.kind != "single":
            ax.axvspan(ph.start, ph.end, color=COLORS["double"], lw=0, zorder=0, label=label)
            label = None


def plot_timeseries(walk: WalkResult, *, fig: Any = None) -> Figure:
    """ZMP reference, ZMP and CoM over time (x and y), and the ZMP margin.

    Grey bands mark the phases with both feet on the floor.

    Parameters
    ----------
    walk : WalkResult
        From :func:`~previewctl.walking.generate_walk`.
    fig : matplotlib Figure, optional
        Draw into this (empty) figure; default a new ``pyplot`` figure.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> from previewctl import walking
    >>> fig = walking.plot_timeseries(walking.generate_walk(walking.straight_walk(2), zc=0.8))
    >>> [ax.get_ylabel() for ax in fig.axes]
    ['x (m)', 'y (m)', 'margin (mm)']
    """
    fig = _figure((9.0, 7.5)) if fig is None else fig
    axes = fig.subplots(3, 1, sharex=True, height_ratios=[1.0, 1.0, 0.7])
    t = walk.t
    for j, (ax, name) in enumerate(zip(axes[:2], ("x", "y"), strict=True)):
        _shade_double_support(ax, walk)
        ax.plot(t, walk.zmp_ref[:, j], color=COLORS["ref"], lw=3.0, alpha=0.45, label="ZMP reference")
        ax.plot(t, walk.zmp[:, j], color=COLORS["zmp"], lw=1.0, label="ZMP")
        ax.plot(t, walk.com[:, j], color=COLORS["com"], lw=1.6, label="CoM")
        ax.set_ylabel(f"{name} (m)")
        ax.grid(True, alpha=0.3)
    # above the data, between the title and the first panel: it covers no line
    axes[0].legend(loc="lower left", bbox_to_anchor=(0.0, 1.01), ncols=4, frameon=False, fontsize="small",
                   borderaxespad=0.0)
    ax = axes[2]
    _shade_double_support(ax, walk)
    ax.plot(t, 1e3 * walk.ref_margin, color=COLORS["ref"], lw=3.0, alpha=0.45, label="reference")
    ax.plot(t, 1e3 * walk.margin, color=COLORS["zmp"], lw=1.0, label="ZMP")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_ylabel("margin (mm)")
    ax.set_xlabel("time (s)")
    ax.set_xlim(t[0], t[-1])
    ax.grid(True, alpha=0.3)
    ax.set_ylim(min(0.0, 1e3 * float(walk.margin.min())) - 10.0, None)
    handles, labels = ax.get_legend_handles_labels()
    ax.legend(handles[1:], labels[1:], loc="lower left", bbox_to_anchor=(0.0, 1.01), frameon=False, ncols=2,
              fontsize="small", title="ZMP distance to the edge of the support polygon",
              title_fontsize="small", alignment="left", borderaxespad=0.0)
    fig.suptitle(_title(walk), fontsize="medium")
    return fig


def plot_top_view(walk: WalkResult, *, ax: Any = None, pyplot: bool = True) -> Figure:
    """Top view: the footprints, numbered in plan order, and the ZMP and CoM paths.

    Parameters
    ----------
    walk : WalkResult
    ax : matplotlib Axes, optional
        Draw into these axes (their aspect is set equal); default a new
        figure sized to the plan.
    pyplot : bool
        A new figure is ``pyplot``'s (default) or built on Agg alone.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> from previewctl import walking
    >>> fig = walking.plot_top_view(walking.generate_walk(walking.straight_walk(2), zc=0.8))
    >>> fig.axes[0].get_xlabel(), fig.axes[0].get_ylabel()
    ('x (m)', 'y (m)')
    """
    from matplotlib.patches import Polygon

    plan = walk.plan
    corners = np.vstack([f.corners(plan.footprint) for f in plan.footsteps])
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    pad = 0.05 * max(hi - lo) + 0.02
    lo, hi = lo - pad, hi + pad
    span = hi - lo
    width = 10.0
    # equal axes over the full width; room below for the labels and the legend
    height = float(np.clip((width - 0.8) * span[1] / span[0], 1.5, 9.0)) + 1.6
    own = ax is None
    if own:
        fig = _figure((width, height), pyplot)
        ax = fig.subplots()
    else:
        fig = ax.figure
    seen: set[str] = set()
    for i, f in enumerate(plan.footsteps):
        label = f"{f.side} foot" if f.side not in seen else None
        seen.add(f.side)
        foot = f.corners(plan.footprint)
        ax.add_patch(Polygon(foot, closed=True, facecolor=COLORS[f.side], alpha=0.18,
                             edgecolor=COLORS[f.side], lw=1.2, label=label))
        # the footstep's number just outside its footprint, on the side away from the other foot
        outward = f.side == "left"
        ax.annotate(str(i), (f.x, foot[:, 1].max() if outward else foot[:, 1].min()),
                    xytext=(0, 2 if outward else -2), textcoords="offset points", ha="center",
                    va="bottom" if outward else "top", fontsize="small", color=COLORS[f.side])
    ax.plot(walk.zmp_ref[:, 0], walk.zmp_ref[:, 1], color=COLORS["ref"], lw=3.0, alpha=0.45,
            label="ZMP reference")
    ax.plot(walk.zmp[:, 0], walk.zmp[:, 1], color=COLORS["zmp"], lw=1.0, label="ZMP")
    ax.plot(walk.com[:, 0], walk.com[:, 1], color=COLORS["com"], lw=1.8, label="CoM")
    ax.plot(*walk.com[0], "o", color=COLORS["com"], ms=5, label="CoM start")
    ax.plot(*walk.com[-1], "s", color=COLORS["com"], ms=5, label="CoM end")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, alpha=0.3)
    if own:
        fig.legend(loc="outside lower center", ncols=7, frameon=False, fontsize="small")
    else:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, fontsize="small")
    ax.set_title(f"Top view: footprints {plan.footprint.length:g} x {plan.footprint.width:g} m, "
                 "numbered in plan order", fontsize="medium")
    return fig


def save_figures(walk: WalkResult, directory: str | Path, *, dpi: int = 130) -> tuple[Path, Path]:
    """Write ``walk_time.png`` (:func:`plot_timeseries`) and ``walk_top.png`` (:func:`plot_top_view`).

    The figures are built on Agg without ``pyplot`` (no window, nothing left open).

    Parameters
    ----------
    walk : WalkResult
    directory : str or Path
        Created if needed.
    dpi : int

    Returns
    -------
    (Path, Path)
        The two files.

    Examples
    --------
    >>> import tempfile
    >>> from previewctl import walking
    >>> walk = walking.generate_walk(walking.straight_walk(2), zc=0.8)
    >>> with tempfile.TemporaryDirectory() as d:
    ...     [p.name for p in walking.save_figures(walk, d)]
    ['walk_time.png', 'walk_top.png']
    """
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    paths = (out / "walk_time.png", out / "walk_top.png")
    figures = (plot_timeseries(walk, fig=_figure((9.0, 7.5), managed=False)),
               plot_top_view(walk, pyplot=False))
    for fig, path in zip(figures, paths, strict=True):
        savefig(fig, path, dpi=dpi)  # a temporary name renamed when complete
    return paths
