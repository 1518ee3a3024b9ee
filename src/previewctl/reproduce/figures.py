"""Figures 2 and 3 of the paper, redrawn from our runs (matplotlib, no pyplot state)."""

from __future__ import annotations

from pathlib import Path

from .._atomic import savefig
from ..simulation import SimulationResult

__all__ = ["response_figure"]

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
) -> Path:
    """One panel per channel (index, label, unit) of ``signal`` ("y" or "x"), and the inputs.

    The legends sit outside the axes, on the right, so they cover no data.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = len(channels) + (1 if show_input else 0)
    fig = Figure(figsize=(8.0, 2.6 * rows), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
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
    axes[0].legend(fontsize="small", **outside)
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
        ax.legend(fontsize="x-small", **outside)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title)
    return savefig(fig, path, dpi=110)
