"""Figures of simulated runs: output against reference, control, error, adaptive gains, batches.

Every function takes :class:`~previewctl.simulation.SimulationResult` objects
(a dict ``label -> result`` overlays several designs, one colour each, the
same colour in every panel), returns a :class:`matplotlib.figure.Figure` and,
given ``path``, saves it as PNG. The figures are built on
:class:`matplotlib.figure.Figure` with the Agg canvas directly, not through
``pyplot``: nothing global (backend, interactive state, open-figure list)
changes, and they work on headless machines.

matplotlib is an optional dependency: ``pip install previewctl[plot]``.

Time axes are in seconds (``k dt``). Outputs are drawn as lines (sampled
continuous signals), control inputs as stairs (held over each sample, the
zero-order hold the plant sees).

Examples
--------
>>> import numpy as np
>>> import previewctl as pc
>>> from previewctl import plots
>>> servo = pc.models.servomechanism()
>>> r = np.where(np.arange(150) * 0.2 >= 5.0, 1.0, 0.0)
>>> runs = {f"h = {h}": pc.simulate(servo, pc.design_preview(servo, Q=20, R=1, horizon=h), r)
...         for h in (0, 7)}
>>> fig = plots.plot_response(runs, output_labels=["theta_L [rad]"])
>>> [ax.get_xlabel() for ax in fig.axes]
['time [s]']
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ._validation import FloatArray
from .simulation import BatchResult, SimulationResult

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "plot_batch",
    "plot_control",
    "plot_error",
    "plot_gains",
    "plot_overview",
    "plot_response",
    "save",
]

Results = SimulationResult | Mapping[str, SimulationResult]
Labels = Sequence[str] | None

_INSTALL = "previewctl.plots needs matplotlib: pip install previewctl[plot]"
# the reference is piecewise constant over the samples: stairs, dashed black
_REF_STYLE: dict[str, Any] = {"color": "k", "linestyle": "--", "linewidth": 1.2, "drawstyle": "steps-post"}
# designs: one colour and one line style each, so overlapping responses stay visible
_STYLES = ("-", "-.", (0, (1, 1.2)), (0, (6, 1.5, 1, 1.5, 1, 1.5)))
_TIME = "time [s]"


# -- plumbing ----------------------------------------------------------------------
def _new_figure(rows: int, *, width: float = 8.0, row_height: float = 2.6) -> tuple[Figure, list[Axes]]:
    """A constrained-layout Figure on an Agg canvas with ``rows`` stacked axes sharing time."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - exercised only without matplotlib
        raise ImportError(_INSTALL) from exc
    fig = Figure(figsize=(width, 0.9 + row_height * rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = list(fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0])
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel(_TIME)
    return fig, axes


def save(fig: Figure, path: str | Path, *, dpi: int = 150) -> Path:
    """Save ``fig`` as PNG at ``path`` (parent folders created); returns the path."""
    from ._atomic import savefig  # written to a temporary name and renamed: never a partial PNG

    return savefig(fig, Path(path), dpi=dpi, format="png")


def _finish(fig: Figure, title: str | None, path: str | Path | None) -> Figure:
    if title:
        fig.suptitle(title)
    if path is not None:
        save(fig, path)
    return fig


def _as_runs(results: Results) -> dict[str, SimulationResult]:
    if isinstance(results, SimulationResult):
        return {"": results}
    if not isinstance(results, Mapping) or not results:
        raise TypeError(
            "results must be a SimulationResult or a non-empty dict label -> SimulationResult, "
            f"got {type(results).__name__}"
        )
    bad = [k for k, v in results.items() if not isinstance(v, SimulationResult)]
    if bad:
        raise TypeError(f"results[{bad[0]!r}] is not a SimulationResult")
    return {str(k): v for k, v in results.items()}


def _channels(name: str, runs: dict[str, SimulationResult], channels: Sequence[int] | None) -> list[int]:
    width = getattr(next(iter(runs.values())), name).shape[1]
    if any(getattr(r, name).shape[1] != width for r in runs.values()):
        raise ValueError(f"the results have different numbers of {name} channels")
    picked = list(range(width)) if channels is None else [int(c) for c in channels]
    if not picked or any(not 0 <= c < width for c in picked):
        raise ValueError(f"channels must be indices in 0..{width - 1}, got {channels!r}")
    return picked


def _label(labels: Labels, symbol: str, channel: int, count: int, kind: str) -> str:
    if labels is None:
        return symbol if count == 1 else f"{symbol}{channel}"
    if len(labels) != count:
        raise ValueError(f"{kind}_labels must have one entry per channel ({count}), got {len(labels)}")
    return labels[channel]


def _colors(runs: Mapping[str, SimulationResult]) -> dict[str, str]:
    return {name: f"C{i % 10}" for i, name in enumerate(runs)}


def _styles(runs: Mapping[str, SimulationResult]) -> dict[str, dict[str, Any]]:
    """Colour, line style and width of every run (later runs a little thinner)."""
    return {
        name: {"color": f"C{i % 10}", "linestyle": _STYLES[i % len(_STYLES)], "lw": max(2.0 - 0.3 * i, 1.1)}
        for i, name in enumerate(runs)
    }


def _legend(ax: Axes) -> None:
    labels = ax.get_legend_handles_labels()[1]
    if any(lbl and not lbl.startswith("_") for lbl in labels):
        ax.legend(loc="best", fontsize="small", framealpha=0.85)


def _design_label(name: str, res: SimulationResult | None = None) -> str:
    label = name or "response"
    if res is not None and res.diverged_at is not None:
        label += f" (diverged at t = {res.diverged_at * res.dt:g} s)"
    return label


def _keep_readable(ax: Axes, runs: dict[str, SimulationResult], key: str, ch: int, reference: bool) -> None:
    """With a diverged run among bounded ones, scale the axis to the bounded runs (and the reference)."""
    kept = [r for r in runs.values() if not r.diverged and r.steps]
    if len(kept) == len(runs) or not kept:
        return
    data = [getattr(r, key)[:, ch] for r in kept]
    if reference and key == "y":
        data += [r.r[:, ch] for r in runs.values() if r.steps]
    lo, hi = min(float(d.min()) for d in data), max(float(d.max()) for d in data)
    pad = 0.08 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.1
    ax.set_ylim(lo - pad, hi + pad)


# -- the panels --------------------------------------------------------------------
def _draw_output(ax: Axes, runs: dict[str, SimulationResult], ch: int, key: str, reference: bool) -> None:
    styles = _styles(runs)
    first = next(iter(runs.values()))
    if reference and key == "y":
        ax.plot(first.t, first.r[:, ch], label="reference", zorder=1, **_REF_STYLE)
    for name, res in runs.items():
        if reference and key == "y" and res is not first and not np.array_equal(res.r, first.r[: res.steps]):
            ax.plot(res.t, res.r[:, ch], color=styles[name]["color"], linestyle="--", linewidth=0.9,
                    drawstyle="steps-post")
        ax.plot(res.t, getattr(res, key)[:, ch], label=_design_label(name, res), **styles[name])
        if res.diverged_at is not None:
            ax.axvline(res.diverged_at * res.dt, color=styles[name]["color"], linestyle=":", lw=1.0)
    if key == "e":
        ax.axhline(0.0, color="0.4", linewidth=0.8, zorder=0)


def _draw_control(ax: Axes, runs: dict[str, SimulationResult], ch: int) -> None:
    styles = _styles(runs)
    for name, res in runs.items():
        ax.plot(res.t, res.u[:, ch], drawstyle="steps-post", label=_design_label(name, res), **styles[name])


def _panels(
    runs: dict[str, SimulationResult],
    spec: list[tuple[str, int, str]],
    *,
    reference: bool,
    title: str | None,
    path: str | Path | None,
) -> Figure:
    fig, axes = _new_figure(len(spec))
    for ax, (key, ch, ylabel) in zip(axes, spec, strict=True):
        if key == "u":
            _draw_control(ax, runs, ch)
        else:
            _draw_output(ax, runs, ch, key, reference)
        _keep_readable(ax, runs, key, ch, reference)
        ax.set_ylabel(ylabel)
    # the runs keep their style in every panel: one legend, on the first
    _legend(axes[0])
    axes[0].set_xlim(*_time_span(runs))
    return _finish(fig, title, path)


def _time_span(runs: Mapping[str, SimulationResult]) -> tuple[float, float]:
    ends = [float(r.t[-1]) for r in runs.values() if r.steps]
    return 0.0, max(ends) if ends and max(ends) > 0 else 1.0


def plot_response(
    results: Results,
    *,
    channels: Sequence[int] | None = None,
    output_labels: Labels = None,
    reference: bool = True,
    title: str | None = None,
    path: str | Path | None = None,
) -> Figure:
    """Outputs against the reference, one panel per output channel, designs overlaid.

    Parameters
    ----------
    results : SimulationResult or dict of str to SimulationResult
        The runs to compare; the dict keys are the legend entries.
    channels : sequence of int, optional
        Output channels to draw (all by default).
    output_labels : sequence of str, optional
        Axis label of every output channel with its unit, e.g.
        ``["theta_L [rad]"]`` (default ``y`` or ``y0, y1, ...``).
    reference : bool
        Draw the reference (dashed black; a run whose reference differs from
        the first run's gets its own dashed line in its colour).
    title : str, optional
    path : str or Path, optional
        Save the figure there as PNG.

    Returns
    -------
    matplotlib.figure.Figure
        A run that diverged is cut where it diverged (a vertical dotted
        line, the time in its legend entry); the axes are then scaled to
        the runs that did not.
    """
    runs = _as_runs(results)
    chans = _channels("y", runs, channels)
    p = next(iter(runs.values())).y.shape[1]
    spec = [("y", c, _label(output_labels, "y", c, p, "output")) for c in chans]
    return _panels(runs, spec, reference=reference, title=title, path=path)


def plot_control(
    results: Results,
    *,
    channels: Sequence[int] | None = None,
    input_labels: Labels = None,
    title: str | None = None,
    path: str | Path | None = None,
) -> Figure:
    """Applied control inputs ``u(k)`` (held over each sample), one panel per input.

    Parameters as :func:`plot_response`; ``input_labels`` names each input
    with its unit (default ``u`` or ``u0, u1, ...``).
    """
    runs = _as_runs(results)
    chans = _channels("u", runs, channels)
    m = next(iter(runs.values())).u.shape[1]
    spec = [("u", c, _label(input_labels, "u", c, m, "input")) for c in chans]
    return _panels(runs, spec, reference=False, title=title, path=path)


def plot_error(
    results: Results,
    *,
    channels: Sequence[int] | None = None,
    output_labels: Labels = None,
    title: str | None = None,
    path: str | Path | None = None,
) -> Figure:
    """Tracking errors ``e = y - r``, one panel per output channel.

    Parameters as :func:`plot_response`; the axis reads ``e: <output label>``.
    """
    runs = _as_runs(results)
    chans = _channels("e", runs, channels)
    p = next(iter(runs.values())).e.shape[1]
    spec = [("e", c, "e: " + _label(output_labels, "y", c, p, "output")) for c in chans]
    return _panels(runs, spec, reference=False, title=title, path=path)


def plot_overview(
    results: Results,
    *,
    output_labels: Labels = None,
    input_labels: Labels = None,
    title: str | None = None,
    path: str | Path | None = None,
) -> Figure:
    """Output against reference, tracking error and control input in one figure (all channels)."""
    runs = _as_runs(results)
    first = next(iter(runs.values()))
    p, m = _channels("y", runs, None), _channels("u", runs, None)
    spec = [("y", c, _label(output_labels, "y", c, len(p), "output")) for c in p]
    spec += [("e", c, "e: " + _label(output_labels, "y", c, len(p), "output")) for c in p]
    spec += [("u", c, _label(input_labels, "u", c, first.u.shape[1], "input")) for c in m]
    return _panels(runs, spec, reference=True, title=title, path=path)


# -- adaptive runs -------------------------------------------------------------------
def _flat(trace: FloatArray) -> tuple[FloatArray, list[str]]:
    """``(N, ...)`` to ``(N, k)`` columns with index labels ``[i, j]``."""
    if trace.ndim == 1:
        return trace[:, None], [""]
    names = ["[" + ", ".join(str(i) for i in idx) + "]" for idx in np.ndindex(*trace.shape[1:])]
    return trace.reshape(trace.shape[0], -1), names


def plot_gains(
    results: Results,
    *,
    key: str = "gains",
    lyapunov: str | None = "lyapunov",
    max_legend: int = 12,
    title: str | None = None,
    path: str | Path | None = None,
) -> Figure:
    """The adaptive gains over time, ``res.extra[key]`` of shape ``(N, ...)``.

    Every entry of the gain array is one line (labelled by its index, e.g.
    ``K[0, 2]``); one panel per run. If the runs also recorded
    ``res.extra[lyapunov]`` (``(N,)``), a last panel shows it for every run.

    Parameters
    ----------
    results : SimulationResult or dict of str to SimulationResult
        Runs of an adaptive controller, whose ``record()`` gave ``key``.
    key : str
        The recorded trace to draw.
    lyapunov : str or None
        The recorded Lyapunov trace, drawn when present (``None``: never).
    max_legend : int
        Above this many gain entries the legend is replaced by a note.
    title : str, optional
    path : str or Path, optional

    Raises
    ------
    ValueError
        A run has no ``extra[key]`` (a fixed controller records nothing).
    """
    runs = _as_runs(results)
    missing = [name or "the result" for name, r in runs.items() if key not in r.extra]
    if missing:
        raise ValueError(
            f"{missing[0]} has no recorded trace extra[{key!r}]; gains are recorded by adaptive "
            "controllers (a fixed design records nothing)"
        )
    v_key = lyapunov if lyapunov is not None and all(lyapunov in r.extra for r in runs.values()) else None
    fig, axes = _new_figure(len(runs) + int(v_key is not None))
    for ax, (name, res) in zip(axes, runs.items(), strict=False):
        cols, names = _flat(np.asarray(res.extra[key], dtype=float))
        for j in range(cols.shape[1]):
            ax.plot(res.t[: cols.shape[0]], cols[:, j], linewidth=1.2, label=f"{key}{names[j]}")
        ax.set_ylabel(f"{key} ({name})" if name else key)
        if cols.shape[1] <= max_legend:
            ax.legend(loc="best", fontsize="small", ncols=min(4, cols.shape[1]), framealpha=0.85)
        else:
            ax.text(0.99, 0.97, f"{cols.shape[1]} entries", transform=ax.transAxes, ha="right", va="top",
                    fontsize="small")
    if v_key is not None:
        ax = axes[-1]
        colors = _colors(runs)
        traces = {name: np.asarray(res.extra[v_key], dtype=float).reshape(-1) for name, res in runs.items()}
        for name, V in traces.items():
            ax.plot(runs[name].t[: V.shape[0]], V, color=colors[name], label=_design_label(name), lw=1.4)
        ax.set_ylabel(f"{v_key} V(k)")
        if all(np.all(V > 0) for V in traces.values()):
            ax.set_yscale("log")
        _legend(ax)
    axes[0].set_xlim(*_time_span(runs))
    return _finish(fig, title, path)


# -- batches -------------------------------------------------------------------------
def plot_batch(
    result: BatchResult,
    *,
    channel: int = 0,
    key: str = "y",
    max_lines: int = 200,
    label: str | None = None,
    title: str | None = None,
    path: str | Path | None = None,
) -> Figure:
    """A Monte Carlo batch: every member (thin lines), the min-max envelope and the reference.

    Parameters
    ----------
    result : BatchResult
        From :func:`~previewctl.simulation.simulate_batch`.
    channel : int
        The channel of ``key`` to draw.
    key : {"y", "u", "e"}
        Output, control input or tracking error.
    max_lines : int
        Draw at most this many members (evenly picked); the envelope uses all.
    label : str, optional
        Axis label with the unit (default ``y0``, ``u0``, ``e0``).
    title, path
        As in :func:`plot_response`. Diverged members are counted in the legend.
    """
    if not isinstance(result, BatchResult):
        raise TypeError(f"result must be a BatchResult, got {type(result).__name__}")
    if key not in ("y", "u", "e"):
        raise ValueError(f"key must be 'y', 'u' or 'e', got {key!r}")
    data = getattr(result, key)
    if not 0 <= channel < data.shape[2]:
        raise ValueError(f"channel must be in 0..{data.shape[2] - 1}, got {channel}")
    fig, (ax,) = _new_figure(1, row_height=3.6)
    t, series = result.t, data[:, :, channel]
    picks = np.unique(np.linspace(0, result.size - 1, min(max_lines, result.size)).astype(int))
    for i, j in enumerate(picks):
        ax.plot(t, series[j], color="C0", alpha=0.25, linewidth=0.7,
                label=f"members ({result.size})" if i == 0 else None)
    finite = np.isfinite(series)
    if finite.any(axis=0).all():
        lo = np.nanmin(np.where(finite, series, np.nan), axis=0)
        hi = np.nanmax(np.where(finite, series, np.nan), axis=0)
        ax.fill_between(t, lo, hi, color="C0", alpha=0.12, linewidth=0, label="min-max envelope")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all members diverged at some sample
        median = np.nanmedian(np.where(finite, series, np.nan), axis=0)
    ax.plot(t, median, color="C1", lw=1.6, label="median")
    if key == "y":
        ax.plot(t, result.r[0, :, channel], label="reference", **_REF_STYLE)
    n_div = int(np.count_nonzero(result.diverged))
    if n_div:
        ax.plot([], [], " ", label=f"{n_div} diverged (cut where they diverge)")
    ax.set_ylabel(label or f"{key}{channel}")
    ax.set_xlim(0.0, float(t[-1]) if t.size > 1 else 1.0)
    _legend(ax)
    return _finish(fig, title, path)
