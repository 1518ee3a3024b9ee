"""Figures 2 and 3 of the paper, redrawn from our runs (matplotlib, no pyplot state)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .._atomic import savefig
from ..simulation import SimulationResult

__all__ = ["Canvases", "response_figure"]

DPI = 110
#: fixed margins [inches]: y tick labels and label; x tick labels and label; the title; between panels
LEFT_IN, BOTTOM_IN, TOP_IN, GAP_IN = 0.95, 0.55, 0.45, 0.22

LABELS = {"adaptive": "adaptive control (no preview)", "preview": "classical preview",
          "apc": "adaptive preview control", "self_tuning": "self-tuning preview"}
COLORS = {"adaptive": "tab:green", "preview": "tab:blue", "apc": "tab:red", "self_tuning": "tab:purple"}
#: dashed where a curve may lie on another (the self-tuning controller on the nominal plant is the
#: classical one)
STYLES = {"self_tuning": "--"}


def response_figure(
    runs: dict[str, SimulationResult],
    channels: list[tuple[int, str, str]],
    path: Path,
    *,
    title: str,
    signal: str = "y",
    show_input: bool = True,
    input_label: str = "control u",
    input_names: tuple[str, ...] | None = None,
    canvases: Canvases | None = None,
) -> Path:
    """One panel per channel (index, label, unit) of ``signal`` ("y" or "x"), and the inputs.

    The legends sit outside the axes, on the right, so they cover no data.
    The layout is fixed in inches (:func:`_fixed_layout`), the right margin
    measured from the legends alone: a constrained layout measured every
    tick label twice more before the drawing, most of a figure's cost.
    ``canvases`` keeps the figures of earlier calls: one with as many panels
    is emptied and drawn again (the same pixels as a new one, without
    building the axes and their ticks again).
    """
    rows = len(channels) + (1 if show_input else 0)
    fig, axes = (canvases if canvases is not None else Canvases()).get(rows)
    any_run = next(iter(runs.values()))
    for ax, (idx, label, unit) in zip(axes, channels, strict=False):
        if signal == "y":
            ax.step(any_run.t, any_run.r[:, idx], where="post", color="k", lw=1.0, ls="--", label="reference")
        for name, res in runs.items():
            data = res.y[:, idx] if signal == "y" else res.x[:, idx]
            tag = LABELS.get(name, name) + (" (diverged)" if res.diverged else "")
            ax.plot(res.t, data, color=COLORS.get(name), lw=1.6, label=tag, marker=".", ms=3,
                    ls=STYLES.get(name, "-"))
        ax.set_ylabel(f"{label} [{unit}]")
        ax.grid(True, alpha=0.4)
    outside = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "borderaxespad": 0.0, "frameon": False}
    legends = [axes[0].legend(fontsize="small", **outside)]
    if show_input:
        ax = axes[-1]
        for name, res in runs.items():
            for j in range(res.u.shape[1]):
                channel = input_names[j] if input_names else f"u{j}"
                ax.step(res.t, res.u[:, j], where="post", color=COLORS.get(name), lw=1.2,
                        ls=STYLES.get(name, "-") if j == 0 else ":",
                        label=f"{name} {channel}" if res.u.shape[1] > 1 else name)
        ax.set_ylabel(input_label)
        ax.grid(True, alpha=0.4)
        legends.append(ax.legend(fontsize="x-small", **outside))
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title)
    _fixed_layout(fig, legends)
    return savefig(fig, path, dpi=DPI)


class Canvases:
    """Figures kept for reuse, by number of panels (one per :func:`response_figure` layout)."""

    def __init__(self) -> None:
        self._figs: dict[int, tuple[Any, Any]] = {}

    def get(self, rows: int) -> tuple[Any, Any]:
        """A figure of ``rows`` shared-x panels with nothing drawn on it, and its axes."""
        if rows in self._figs:
            fig, axes = self._figs[rows]
            for ax in axes:
                for artist in [*ax.lines, *ax.collections, *ax.texts]:
                    artist.remove()
                if ax.get_legend() is not None:
                    ax.get_legend().remove()
                ax.set_ylabel("")
                ax.set_xlabel("")
                ax.relim()
                ax.set_prop_cycle(None)
            return fig, axes
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(8.0, 2.6 * rows), dpi=DPI)
        FigureCanvasAgg(fig)
        axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
        self._figs[rows] = (fig, axes)
        return fig, axes


def _fixed_layout(fig: Any, legends: list[Any]) -> None:
    """Margins in inches: room for the y labels on the left, the title on top, the x label below,
    and on the right the widest legend (measured: the legends' text is all that varies)."""
    width, height = fig.get_size_inches()
    renderer = fig.canvas.get_renderer()
    legend_in = max(leg.get_window_extent(renderer).width for leg in legends) / fig.dpi
    right_in = legend_in + 0.2  # the legends start 1 % of the axes' width right of them
    rows = len(fig.axes)
    panel_in = (height - TOP_IN - BOTTOM_IN - (rows - 1) * GAP_IN) / rows
    fig.subplots_adjust(left=LEFT_IN / width, right=1.0 - right_in / width, bottom=BOTTOM_IN / height,
                        top=1.0 - TOP_IN / height, hspace=GAP_IN / panel_in)
