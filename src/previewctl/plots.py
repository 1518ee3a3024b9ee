"""Figures of simulated runs: output against reference, control, error, adaptive gains, batches.

Every function takes :class:`~previewctl.simulation.SimulationResult` objects
(a dict ``label -> result`` overlays several designs, one colour each, the
same colour in every panel), returns a :class:`matplotlib.figure.Figure` and,
given ``path``, saves it as PNG.

Where the figure comes from, as matplotlib users expect:

- ``ax=``: draw into your axes (one ``Axes``, or a sequence with one per
  panel); the figure returned is theirs.
- ``fig=``: draw into your figure (its panels are added with ``fig.subplots``).
- neither: a new figure through ``pyplot`` (``plt.show()`` shows it,
  ``plt.close(fig)`` frees it), unless ``path`` is given: a figure that is
  only written to a file is built on the Agg canvas without ``pyplot``, so
  scripts and the CLI leave no open figures and need no display.

Legends sit outside the axes, on the right, so they never cover data.

The axes are labelled with the channel names and units the model carries
(``DiscreteSystem(..., outputs=["theta_L"], units={"theta_L": "rad"})``;
the built-in models have theirs), which :func:`~previewctl.simulate` passes
to its result: ``theta_L [rad]`` rather than ``y``. ``output_labels`` and
``input_labels`` override them.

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

import textwrap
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
    "new_figure",
    "plot_batch",
    "plot_control",
    "plot_error",
    "plot_gains",
    "plot_overview",
    "plot_preview_gains",
    "plot_response",
    "plot_states",
    "preview_gains",
    "save",
    "target_axes",
]

Results = SimulationResult | Mapping[str, SimulationResult]
Labels = Sequence[str] | None

_INSTALL = "previewctl.plots needs matplotlib: pip install matplotlib"
# the reference is piecewise constant over the samples: stairs, dashed black
_REF_STYLE: dict[str, Any] = {"color": "k", "linestyle": "--", "linewidth": 1.2, "drawstyle": "steps-post"}
# designs: one colour and one line style each, so overlapping responses stay visible
_STYLES = ("-", "-.", (0, (1, 1.2)), (0, (6, 1.5, 1, 1.5, 1, 1.5)))
_TIME = "time [s]"
# the limits of a constrained design (Kind.limits): hard dashed, soft dotted (dark red), the rate band
# dash-dotted (dark grey)
_LIMIT_STYLE: dict[str, dict[str, Any]] = {
    "hard limit": {"color": "darkred", "linestyle": (0, (5, 2)), "linewidth": 1.2},
    "soft limit": {"color": "darkred", "linestyle": (0, (1, 1.5)), "linewidth": 1.3},
    "rate limit (from u(k-1))": {"color": "0.2", "linestyle": (0, (4, 1.5, 1, 1.5)), "linewidth": 0.8},
}
_LIMIT_LABELS = frozenset({"saturation limit", *_LIMIT_STYLE})


# -- plumbing ----------------------------------------------------------------------
def new_figure(*, figsize: tuple[float, float], managed: bool) -> Figure:
    """A constrained-layout figure: through ``pyplot`` when ``managed`` (and importable), else on Agg.

    Parameters
    ----------
    figsize : (float, float)
        Width and height in inches.
    managed : bool
        ``pyplot``'s (``plt.show()`` shows it) or a bare Agg figure.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ImportError
        matplotlib is not installed.

    Examples
    --------
    >>> from previewctl import plots
    >>> fig = plots.new_figure(figsize=(4.0, 3.0), managed=False)  # Agg canvas, no pyplot
    >>> [float(v) for v in fig.get_size_inches()]
    [4.0, 3.0]
    """
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - exercised only without matplotlib
        raise ImportError(_INSTALL) from exc
    if managed:
        try:
            import matplotlib.pyplot as plt
        except ImportError:  # pragma: no cover - pyplot needs a GUI-less backend only
            pass
        else:
            return plt.figure(figsize=figsize, layout="constrained")
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def target_axes(
    rows: int, cols: int = 1, *, ax: Any = None, fig: Any = None, path: Any = None,
    width: float = 8.0, row_height: float = 2.6, sharex: bool = True,
) -> tuple[Figure, list[Axes]]:
    """The ``rows x cols`` axes to draw into: the caller's ``ax`` (one per panel), a grid on ``fig``, or new.

    Parameters
    ----------
    rows, cols : int
        The panels.
    ax : Axes or sequence of Axes, optional
    fig : Figure, optional
    path : str or Path, optional
        A new figure is ``pyplot``'s unless a path is given (:func:`new_figure`).
    width, row_height : float
        Size of a new figure, inches.
    sharex : bool
        The panels of a new grid share the x axis.

    Returns
    -------
    (Figure, list of Axes)

    Raises
    ------
    ValueError
        ``ax`` has not one entry per panel, or both ``ax`` and ``fig`` are given.

    Examples
    --------
    >>> from previewctl import plots
    >>> fig, axes = plots.target_axes(2, fig=plots.new_figure(figsize=(8.0, 6.1), managed=False))
    >>> len(axes), axes[0].figure is fig
    (2, True)
    """
    if ax is not None and fig is not None:
        raise ValueError("give ax= or fig=, not both")
    if ax is not None:
        axes = [ax] if hasattr(ax, "plot") else list(np.ravel(np.asarray(ax, dtype=object)))
        if len(axes) != rows * cols or not all(hasattr(a, "plot") for a in axes):
            raise ValueError(f"ax must be {rows * cols} matplotlib Axes (one per panel), got {len(axes)}")
        return axes[0].figure, axes
    if fig is None:
        fig = new_figure(figsize=(width, 0.9 + row_height * rows), managed=path is None)
    grid = fig.subplots(rows, cols, sharex=sharex, squeeze=False)
    return fig, list(grid.ravel())


def _new_figure(
    rows: int, *, ax: Any = None, fig: Any = None, path: Any = None, width: float = 8.0,
    row_height: float = 2.6,
) -> tuple[Figure, list[Axes]]:
    """``rows`` stacked axes sharing time (:func:`target_axes`), gridded, the last with the time label."""
    fig, axes = target_axes(rows, ax=ax, fig=fig, path=path, width=width, row_height=row_height)
    for a in axes:
        a.grid(True, alpha=0.3)
    axes[-1].set_xlabel(_TIME)
    return fig, axes


def save(fig: Figure, path: str | Path, *, dpi: int = 150) -> Path:
    """Save ``fig`` as PNG at ``path`` (parent folders created), atomically.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or Path
    dpi : int

    Returns
    -------
    Path
        ``path``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from previewctl import plots
    >>> fig = plots.new_figure(figsize=(2.0, 2.0), managed=False)
    >>> out = plots.save(fig, pathlib.Path(tempfile.mkdtemp()) / "empty.png")
    >>> out.suffix, out.stat().st_size > 0
    ('.png', True)
    """
    from ._atomic import savefig  # written to a temporary name and renamed: never a partial PNG

    return savefig(fig, Path(path), dpi=dpi, format="png")


def _finish(fig: Figure, title: str | None, path: str | Path | None, *, on: Axes | None = None) -> Figure:
    """The title (over the figure, or on the axes ``on``: the first of the caller's ``ax=``); save."""
    if title and on is not None:
        on.set_title(title)
    elif title:
        # wrapped to the figure's width (about 11 characters an inch at the title's size)
        width = max(int(fig.get_figwidth() * 11), 40)
        lines = [part for line in title.splitlines() for part in (textwrap.wrap(line, width) or [""])]
        fig.suptitle("\n".join(lines))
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


def _run_labels(runs: dict[str, SimulationResult], key: str, given: Labels) -> Labels:
    """``given``, or the first run's channel names with their units (``None`` when it has none)."""
    if given is not None:
        return given
    first = next(iter(runs.values()))
    labels = [first.label(key, c) for c in range(getattr(first, key).shape[1])]
    return None if any(lbl is None for lbl in labels) else [str(lbl) for lbl in labels]


def _design_names(designs: Any, attr: str, given: Labels) -> Labels:
    """``given``, or the channel names of the first design's model (``None`` when it has none)."""
    if given is not None:
        return given
    first = next(iter(designs.values())) if isinstance(designs, Mapping) and designs else designs
    names = getattr(getattr(first, "system", None), attr, None)
    return list(names) if names is not None else None


def _colors(runs: Mapping[str, SimulationResult]) -> dict[str, str]:
    return {name: f"C{i % 10}" for i, name in enumerate(runs)}


def _styles(runs: Mapping[str, SimulationResult]) -> dict[str, dict[str, Any]]:
    """Colour, line style and width of every run (later runs a little thinner)."""
    return {
        name: {"color": f"C{i % 10}", "linestyle": _STYLES[i % len(_STYLES)], "lw": max(2.0 - 0.3 * i, 1.1)}
        for i, name in enumerate(runs)
    }


def _legend(ax: Axes, *, ncols: int = 1) -> None:
    """The legend outside the axes, at their right: it never covers data."""
    labels = ax.get_legend_handles_labels()[1]
    if any(lbl and not lbl.startswith("_") for lbl in labels):
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize="small",
                  ncols=ncols, frameon=False)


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


#: the largest |value| an axis spans: past it the span (hi - lo) overflows matplotlib's tick arithmetic
AXIS_MAX = 1e306


def _within_range(ax: Axes) -> None:
    """Clamp the y-axis to +-:data:`AXIS_MAX` (signals near the float limit are drawn, cut at the edge)."""
    lo, hi = ax.get_ylim()
    if max(abs(lo), abs(hi)) > AXIS_MAX:
        ax.set_ylim(max(lo, -AXIS_MAX), min(hi, AXIS_MAX))


def _identical(runs: dict[str, SimulationResult], key: str, ch: int) -> dict[str, str]:
    """Runs whose curve of channel ``ch`` equals an earlier run's (to rounding): name -> that run's label.

    Such a curve lies exactly on the other; its legend entry says so (its line style differs).
    """
    out: dict[str, str] = {}
    names = list(runs)
    for i, name in enumerate(names):
        a = getattr(runs[name], key)[:, ch]
        for other in names[:i]:
            b = getattr(runs[other], key)[:, ch]
            scale = max(float(np.max(np.abs(b))) if b.size else 0.0, 1e-300)
            if a.shape == b.shape and np.all(np.isfinite(a)) \
                    and np.allclose(a, b, rtol=0.0, atol=1e-9 * scale):
                out[name] = _design_label(other)
                break
    return out


def _with_note(label: str, name: str, same: dict[str, str]) -> str:
    return f"{label} (identical to {same[name]})" if name in same else label


def _limit_series(limits: Any, runs: dict[str, SimulationResult]) -> dict[str, tuple[Any, ...]]:
    """Run name -> the limits of its design over the run (``Kind.limits``): ``limits`` is a design (of
    the first run) or a mapping run label -> design; a design whose kind declares no limits gives none."""
    if limits is None:
        return {}
    from .kinds import kind_of

    given = limits if isinstance(limits, Mapping) else {next(iter(runs)): limits}
    out: dict[str, tuple[Any, ...]] = {}
    for name, design in given.items():
        if str(name) not in runs:
            raise ValueError(f"limits: no run named {name!r}; the runs are {list(runs)}")
        kind = kind_of(design)
        if kind is None:
            raise TypeError("limits must be a design of a registered kind (or a mapping run label -> "
                            f"design), got {type(design).__name__}")
        if kind.limits is not None:
            out[str(name)] = tuple(kind.limits(design, runs[str(name)].steps))
    return out


def _finite(a: Any) -> FloatArray:
    v = np.array(a, dtype=float)
    v[~np.isfinite(v)] = np.nan
    return v


def _draw_limits(ax: Axes, runs: dict[str, SimulationResult], bounds: dict[str, tuple[Any, ...]], key: str,
                 ch: int) -> None:
    """The limits on quantity ``key`` (``u``, ``y``, ``x``), channel ``ch``, as step lines over the samples;
    a rate limit on the input panel as the band ``u(k-1) + [lower, upper]`` around its run's input."""
    drawn: list[tuple[str, FloatArray]] = []
    for name, series in bounds.items():
        res = runs[name]
        for lim in series:
            if lim.channel != ch or lim.quantity not in (key, "du" if key == "u" else key):
                continue
            if lim.quantity == "du":
                label = "rate limit (from u(k-1))"
                prev = res.u[:-1, ch]
                pairs = [(res.t[1:], prev + np.asarray(b)[1:]) for b in (lim.lower, lim.upper)]
            else:
                label = "soft limit" if lim.soft else "hard limit"
                pairs = [(res.t, np.asarray(lim.lower)), (res.t, np.asarray(lim.upper))]
            for t, v in pairs:
                v = _finite(v)
                if not np.isfinite(v).any() or any(lbl == label and a.shape == v.shape
                                                   and np.allclose(a, v, equal_nan=True) for lbl, a in drawn):
                    continue
                shown = any(lbl == label for lbl, _ in drawn)
                ax.plot(t, v, drawstyle="steps-post", zorder=1.5, label=None if shown else label,
                        **_LIMIT_STYLE[label])
                drawn.append((label, v))


# -- the panels --------------------------------------------------------------------
def _draw_output(ax: Axes, runs: dict[str, SimulationResult], ch: int, key: str, reference: bool) -> None:
    styles = _styles(runs)
    same = _identical(runs, key, ch)
    # the reference of the longest run (a diverged run is cut short), the others compared on their length
    first_name, first = max(runs.items(), key=lambda kv: kv[1].steps)

    def same_reference(r: SimulationResult) -> bool:
        n = min(r.steps, first.steps)
        return bool(np.array_equal(r.r[:n], first.r[:n]))

    if reference and key == "y":
        own = [n for n, r in runs.items() if r is not first and not same_reference(r)]
        label = "reference" if not own else f"reference ({_design_label(first_name)})"
        ax.plot(first.t, first.r[:, ch], label=label, zorder=1, **_REF_STYLE)
    for name, res in runs.items():
        if reference and key == "y" and res is not first and not same_reference(res):
            ax.plot(res.t, res.r[:, ch], color=styles[name]["color"], linestyle="--", linewidth=0.9,
                    drawstyle="steps-post", label=f"reference ({_design_label(name)})")
        ax.plot(res.t, getattr(res, key)[:, ch], label=_with_note(_design_label(name, res), name, same),
                **styles[name])
        if res.diverged_at is not None:
            ax.axvline(res.diverged_at * res.dt, color=styles[name]["color"], linestyle=":", lw=1.0)
    if key == "e":
        ax.axhline(0.0, color="0.4", linewidth=0.8, zorder=0)


def _draw_control(ax: Axes, runs: dict[str, SimulationResult], ch: int, limits: tuple[Any, Any]) -> None:
    styles = _styles(runs)
    same = _identical(runs, "u", ch)
    for name, res in runs.items():
        ax.plot(res.t, res.u[:, ch], drawstyle="steps-post",
                label=_with_note(_design_label(name, res), name, same), **styles[name])
    drawn = False
    m = next(iter(runs.values())).u.shape[1]
    for bound in limits:
        if bound is None:
            continue
        flat = np.asarray(bound, dtype=float).reshape(-1)
        if flat.size not in (1, m):
            raise ValueError(f"u_min/u_max must be a number or {m} numbers (one per input), got {flat.size}")
        value = float(np.broadcast_to(flat, (m,))[ch])
        if np.isfinite(value):
            ax.axhline(value, color="0.35", linestyle=(0, (4, 2)), linewidth=1.0,
                       label=None if drawn else "saturation limit")
            drawn = True


def _panels(
    runs: dict[str, SimulationResult],
    spec: list[tuple[str, int, str]],
    *,
    reference: bool,
    title: str | None,
    path: str | Path | None,
    ax: Any = None,
    fig: Any = None,
    saturation: tuple[Any, Any] = (None, None),
    bounds: dict[str, tuple[Any, ...]] | None = None,
) -> Figure:
    fig, axes = _new_figure(len(spec), ax=ax, fig=fig, path=path)
    for a, (key, ch, ylabel) in zip(axes, spec, strict=True):
        if key == "u":
            _draw_control(a, runs, ch, saturation)
        else:
            _draw_output(a, runs, ch, key, reference)
        _keep_readable(a, runs, key, ch, reference)
        if bounds and key in ("u", "y", "x"):
            _draw_limits(a, runs, bounds, key, ch)
        _within_range(a)
        a.set_ylabel(ylabel)
    # the runs keep their style in every panel: one legend for them, on the first; a later panel with
    # limits not in an earlier legend (the saturation limits, a constrained design's) has its own
    _legend(axes[0])
    shown = set(axes[0].get_legend_handles_labels()[1])
    for a in axes[1:]:
        handles, labels = a.get_legend_handles_labels()
        keep = [(h, lbl) for h, lbl in zip(handles, labels, strict=True)
                if lbl in _LIMIT_LABELS and lbl not in shown]
        if keep:
            a.legend(*zip(*keep, strict=True), loc="upper left", bbox_to_anchor=(1.01, 1.0),
                     borderaxespad=0.0, fontsize="small", frameon=False)
            shown |= {lbl for _, lbl in keep}
    axes[0].set_xlim(*_time_span(runs))
    return _finish(fig, title, path, on=axes[0] if ax is not None else None)


def _time_span(runs: Mapping[str, SimulationResult]) -> tuple[float, float]:
    ends = [float(r.t[-1]) for r in runs.values() if r.steps]
    return 0.0, max(ends) if ends and max(ends) > 0 else 1.0


def plot_response(
    results: Results,
    *,
    channels: Sequence[int] | None = None,
    output_labels: Labels = None,
    reference: bool = True,
    limits: Any = None,
    title: str | None = None,
    path: str | Path | None = None,
    ax: Any = None,
    fig: Any = None,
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
        ``["theta_L [rad]"]``. Default: the first run's output names with
        their units (:meth:`~previewctl.SimulationResult.label`, from the
        model's ``outputs=`` and ``units=``), else ``y`` or ``y0, y1, ...``.
    reference : bool
        Draw the reference (dashed black; a run whose reference differs from
        the first run's gets its own dashed line in its colour).
    limits : design or dict of str to design, optional
        Draw the limits of a design whose kind declares them (``Kind.limits``:
        a constrained preview controller's input, rate, output and state
        limits): a design is the first run's, a dict gives each run label its
        design. Output limits are drawn on the output panels, input limits
        on the input panels, as step lines over the samples (a window that
        moves is drawn moving; hard dashed, soft dotted, dark red); a rate
        limit as the band ``u(k-1) + [lower, upper]`` around its run's input
        (dash-dotted, dark grey). A design of a kind without limits draws none.
    title : str, optional
    path : str or Path, optional
        Save the figure there as PNG.
    ax : matplotlib Axes or sequence of Axes, optional
        Draw into these (one per panel) instead of a new figure.
    fig : matplotlib Figure, optional
        Draw into this figure (the panels are added to it).

    Returns
    -------
    matplotlib.figure.Figure
        A run that diverged is cut where it diverged (a vertical dotted
        line, the time in its legend entry); the axes are then scaled to
        the runs that did not. Without ``ax``, ``fig`` and ``path`` it is a
        ``pyplot`` figure (``plt.show()`` shows it).

    Raises
    ------
    ValueError
        Channel indices or labels that do not fit the runs, ``ax`` with
        the wrong number of axes, ``limits`` naming a run that is not there.
    TypeError
        ``results`` is not a result or a dict of them; ``limits`` is not a
        design of a registered kind.

    Examples
    --------
    >>> import numpy as np
    >>> import matplotlib.pyplot as plt
    >>> import previewctl as pc
    >>> from previewctl import plots
    >>> servo = pc.models.servomechanism()
    >>> res = pc.simulate(servo, pc.design_preview(servo, Q=20, R=1, horizon=7), np.ones(100))
    >>> fig, ax = plt.subplots()
    >>> plots.plot_response(res, ax=ax, output_labels=["theta_L [rad]"]) is fig
    True
    >>> plt.close(fig)
    """
    runs = _as_runs(results)
    chans = _channels("y", runs, channels)
    p = next(iter(runs.values())).y.shape[1]
    output_labels = _run_labels(runs, "y", output_labels)
    spec = [("y", c, _label(output_labels, "y", c, p, "output")) for c in chans]
    return _panels(runs, spec, reference=reference, title=title, path=path, ax=ax, fig=fig,
                   bounds=_limit_series(limits, runs))


def plot_states(
    results: Results,
    *,
    channels: Sequence[int] | None = None,
    state_labels: Labels = None,
    limits: Any = None,
    title: str | None = None,
    path: str | Path | None = None,
    ax: Any = None,
    fig: Any = None,
) -> Figure:
    """States over time, one panel per state channel, designs overlaid (as :func:`plot_response`).

    Parameters
    ----------
    results : SimulationResult or dict of str to SimulationResult
    channels : sequence of int, optional
        State indices to draw (all by default).
    state_labels : sequence of str, optional
        One label per state of the runs (default: the model's state names with their units).
    limits, title, path, ax, fig
        As in :func:`plot_response` (a state limit is drawn when its row selects one state).

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> from previewctl import plots
    >>> heli = pc.models.helicopter()
    >>> res = pc.simulate(heli, pc.design_preview(heli, Q=20, R=1, horizon=5), np.ones((20, 2)), start="rest")
    >>> fig = plots.new_figure(figsize=(6.0, 4.0), managed=False)
    >>> [a.get_ylabel() for a in plots.plot_states(res, channels=[2, 3], fig=fig).axes]
    ['theta_dot [rad/s]', 'psi_dot [rad/s]']
    """
    runs = _as_runs(results)
    chans = _channels("x", runs, channels)
    n = next(iter(runs.values())).x.shape[1]
    state_labels = _run_labels(runs, "x", state_labels)
    spec = [("x", c, _label(state_labels, "x", c, n, "state")) for c in chans]
    return _panels(runs, spec, reference=False, title=title, path=path, ax=ax, fig=fig,
                   bounds=_limit_series(limits, runs))


def plot_control(
    results: Results,
    *,
    channels: Sequence[int] | None = None,
    input_labels: Labels = None,
    u_min: Any = None,
    u_max: Any = None,
    limits: Any = None,
    title: str | None = None,
    path: str | Path | None = None,
    ax: Any = None,
    fig: Any = None,
) -> Figure:
    """Applied control inputs ``u(k)`` (held over each sample), one panel per input.

    Parameters
    ----------
    results, channels, limits, title, path, ax, fig
        As in :func:`plot_response`.
    input_labels : sequence of str, optional
        Each input with its unit (default: the first run's input names and
        units, else ``u`` or ``u0, u1, ...``).
    u_min, u_max : float or sequence of float, optional
        Saturation limits (a number or one per input, as
        :func:`~previewctl.simulate` takes them), drawn as dashed lines.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        Labels, channels or limits that do not fit the inputs.

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> from previewctl import plots
    >>> servo = pc.models.servomechanism()
    >>> res = pc.simulate(servo, pc.design_preview(servo, Q=20, R=1, horizon=7), np.ones(50), u_max=1.0)
    >>> fig = plots.plot_control(res, u_max=1.0, fig=plots.new_figure(figsize=(8.0, 6.0), managed=False))
    >>> fig.axes[0].get_ylabel()
    'u'
    """
    runs = _as_runs(results)
    chans = _channels("u", runs, channels)
    m = next(iter(runs.values())).u.shape[1]
    input_labels = _run_labels(runs, "u", input_labels)
    spec = [("u", c, _label(input_labels, "u", c, m, "input")) for c in chans]
    return _panels(runs, spec, reference=False, title=title, path=path, ax=ax, fig=fig,
                   saturation=(u_min, u_max), bounds=_limit_series(limits, runs))


def plot_error(
    results: Results,
    *,
    channels: Sequence[int] | None = None,
    output_labels: Labels = None,
    title: str | None = None,
    path: str | Path | None = None,
    ax: Any = None,
    fig: Any = None,
) -> Figure:
    """Tracking errors ``e = y - r``, one panel per output channel.

    Parameters
    ----------
    results, channels, output_labels, title, path, ax, fig
        As in :func:`plot_response`; the axis reads ``error y - r: <output label>``.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        Labels or channels that do not fit the outputs.

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> from previewctl import plots
    >>> servo = pc.models.servomechanism()
    >>> res = pc.simulate(servo, pc.design_preview(servo, Q=20, R=1, horizon=7), np.ones(50))
    >>> fig = plots.plot_error(res, fig=plots.new_figure(figsize=(8.0, 6.0), managed=False))
    >>> fig.axes[0].get_ylabel()
    'error y - r: theta_L [rad]'
    """
    runs = _as_runs(results)
    chans = _channels("e", runs, channels)
    p = next(iter(runs.values())).e.shape[1]
    output_labels = _run_labels(runs, "y", output_labels)
    spec = [("e", c, _error_label(output_labels, c, p)) for c in chans]
    return _panels(runs, spec, reference=False, title=title, path=path, ax=ax, fig=fig)


def _error_label(labels: Labels, channel: int, count: int) -> str:
    name = _label(labels, "y", channel, count, "output")
    return f"error y - r: {name}" if labels is not None else f"error {name} - r{name[1:]}"


def plot_overview(
    results: Results,
    *,
    output_labels: Labels = None,
    input_labels: Labels = None,
    u_min: Any = None,
    u_max: Any = None,
    limits: Any = None,
    title: str | None = None,
    path: str | Path | None = None,
    ax: Any = None,
    fig: Any = None,
) -> Figure:
    """Output against reference, tracking error and control input in one figure (all channels).

    Parameters
    ----------
    results, output_labels, limits, title, path
        As in :func:`plot_response`.
    input_labels, u_min, u_max
        As in :func:`plot_control`.
    ax, fig
        As in :func:`plot_response`; ``ax`` needs one Axes per panel (``2 p + m``).

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> from previewctl import plots
    >>> servo = pc.models.servomechanism()
    >>> res = pc.simulate(servo, pc.design_preview(servo, Q=20, R=1, horizon=7), np.ones(50))
    >>> fig = plots.plot_overview({"h = 7": res}, fig=plots.new_figure(figsize=(8.0, 6.0), managed=False))
    >>> len(fig.axes)  # output, input, error
    3
    """
    runs = _as_runs(results)
    first = next(iter(runs.values()))
    p, m = _channels("y", runs, None), _channels("u", runs, None)
    output_labels = _run_labels(runs, "y", output_labels)
    input_labels = _run_labels(runs, "u", input_labels)
    spec = [("y", c, _label(output_labels, "y", c, len(p), "output")) for c in p]
    spec += [("e", c, _error_label(output_labels, c, len(p))) for c in p]
    spec += [("u", c, _label(input_labels, "u", c, first.u.shape[1], "input")) for c in m]
    return _panels(runs, spec, reference=True, title=title, path=path, ax=ax, fig=fig,
                   saturation=(u_min, u_max), bounds=_limit_series(limits, runs))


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
    design: Any = None,
    input_labels: Labels = None,
    title: str | None = None,
    path: str | Path | None = None,
    ax: Any = None,
    fig: Any = None,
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
    design : AdaptiveController, optional
        The design of the runs: with it, and more than ``max_legend``
        entries (a MIMO plant), each panel shows how far each block of the
        regressor (``x``, ``s``, ``r``, ``d``) has moved from its initial
        gains, one line per input: ``||K_j,block(k) - K_j,block(0)||``.
    input_labels : sequence of str, optional
        Names of the inputs for those lines (default: the first run's input
        names, else ``u0, u1, ...``).
    title : str, optional
    path : str or Path, optional
    ax, fig
        As in :func:`plot_response` (``ax``: one Axes per panel).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        A run has no ``extra[key]`` (a fixed controller records nothing).

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> from previewctl import plots
    >>> servo = pc.models.servomechanism()
    >>> apc = pc.design_apc(servo, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.01)
    >>> res = pc.simulate(pc.models.servomechanism(input_gain=-0.8), apc, np.ones(100))
    >>> fig = plots.plot_gains({"APC": res}, fig=plots.new_figure(figsize=(8.0, 6.0), managed=False))
    >>> len(fig.axes) >= 1
    True
    """
    runs = _as_runs(results)
    missing = [name or "the result" for name, r in runs.items() if key not in r.extra]
    if missing:
        raise ValueError(
            f"{missing[0]} has no recorded trace extra[{key!r}]; gains are recorded by adaptive "
            "controllers (a fixed design records nothing)"
        )
    v_key = lyapunov if lyapunov is not None and all(lyapunov in r.extra for r in runs.values()) else None
    input_labels = input_labels if input_labels is not None else (
        list(next(iter(runs.values())).input_names or ()) or None)
    fig, axes = _new_figure(len(runs) + int(v_key is not None), ax=ax, fig=fig, path=path)
    blocks = getattr(design, "blocks", None)
    for a, (name, res) in zip(axes, runs.items(), strict=False):
        trace = np.asarray(res.extra[key], dtype=float)
        cols, names = _flat(trace)
        if blocks is not None and trace.ndim == 3 and cols.shape[1] > max_legend:
            m = trace.shape[1]
            for j in range(m):
                for b, i, k in blocks:
                    moved = np.linalg.norm(trace[:, j, i:k] - trace[:1, j, i:k], axis=1)
                    a.plot(res.t[: trace.shape[0]], moved, linewidth=1.3,
                           label=f"{b} -> {_label(input_labels, 'u', j, m, 'input')}")
            a.set_ylabel(f"gain change ({name})" if name else "gain change")
            a.set_title("||K(k) - K(0)|| by regressor block and input", fontsize="small", loc="right")
            _legend(a)
            continue
        many = cols.shape[1] > max_legend
        if many:  # too many for a legend: coloured by their (flattened) index, with a colour bar
            from matplotlib import colormaps
            from matplotlib.cm import ScalarMappable
            from matplotlib.colors import Normalize

            norm = Normalize(0, cols.shape[1] - 1)
            cmap = colormaps["viridis"]
        for j in range(cols.shape[1]):
            a.plot(res.t[: cols.shape[0]], cols[:, j], linewidth=1.2, label=f"{key}{names[j]}",
                   color=cmap(norm(j)) if many else None)
        a.set_ylabel(f"{key} ({name})" if name else key)
        if not many:
            _legend(a, ncols=1 + (cols.shape[1] - 1) // 8)
        else:
            bar = a.figure.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=a, pad=0.01)
            bar.set_label(f"entry of {key} ({names[0]} to {names[-1]}, row-major)", fontsize="small")
            a.set_title(f"{cols.shape[1]} entries (plot_preview_gains draws the preview gains by pair)",
                        fontsize="small", loc="right")
    if v_key is not None:
        a = axes[-1]
        colors = _colors(runs)
        traces = {name: np.asarray(res.extra[v_key], dtype=float).reshape(-1) for name, res in runs.items()}
        for name, V in traces.items():
            a.plot(runs[name].t[: V.shape[0]], V, color=colors[name], label=_design_label(name), lw=1.4)
        a.set_ylabel(f"{v_key} V(k)")
        if all(np.all(V > 0) for V in traces.values()):
            a.set_yscale("log")
        _legend(a)
    axes[0].set_xlim(*_time_span(runs))
    return _finish(fig, title, path, on=axes[0] if ax is not None else None)


# -- preview gains -------------------------------------------------------------------
def preview_gains(design: Any, K: Any = None) -> tuple[FloatArray, float | None]:
    """The preview gains ``Kd`` of shape ``(h+1, m, p)`` of a design, and its ``dt``.

    ``design`` is a :class:`~previewctl.PreviewController`, an APC
    (:class:`~previewctl.AdaptiveController` with preview; its initial
    gains, or ``K`` (m, nz), e.g. ``res.extra["gains"][-1]``, the adapted
    gains at the end of a run) or an array ``(h+1, m, p)`` (no ``dt``).

    Parameters
    ----------
    design : PreviewController, AdaptiveController or array_like
    K : array_like (m, nz), optional
        Gains of an APC to read instead of its initial ones.

    Returns
    -------
    (ndarray (h+1, m, p), float or None)

    Raises
    ------
    ValueError
        An MRAC design (no preview) or an array of the wrong rank.

    Examples
    --------
    >>> import previewctl as pc
    >>> from previewctl.plots import preview_gains
    >>> Kd, dt = preview_gains(pc.design_preview(pc.models.servomechanism(), Q=20, R=1, horizon=7))
    >>> Kd.shape, dt
    ((8, 1, 1), 0.2)
    """
    from .kinds import kind_of

    kind = kind_of(design)
    if kind is not None and kind.preview_gains is not None:
        Kd, dt = kind.preview_gains(design, None if K is None else np.asarray(K, dtype=float))
        return np.asarray(Kd, dtype=float), dt
    arr = np.asarray(design, dtype=float)
    if arr.ndim != 3:
        raise ValueError(f"preview gains must be a design or an array (h+1, m, p), got shape {arr.shape}")
    return arr, None


def plot_preview_gains(
    designs: Any,
    *,
    output_labels: Labels = None,
    input_labels: Labels = None,
    dt: float | None = None,
    title: str | None = None,
    path: str | Path | None = None,
    ax: Any = None,
    fig: Any = None,
) -> Figure:
    """The preview gains over the look-ahead time, one panel per input-output pair.

    Panel ``(j, q)`` shows ``Kd[i][j, q]``, the gain from the reference of
    output ``q`` seen ``i dt`` seconds ahead to input ``j``, for every design
    overlaid (readable for MIMO plants, where one line per entry is not).

    Parameters
    ----------
    designs : design, array (h+1, m, p), or dict of str to either
        See :func:`preview_gains`; a dict overlays several (e.g. an APC's
        initial and adapted gains).
    output_labels, input_labels : sequence of str, optional
        Channel names (default: the first design's model's names, else
        ``y0..``, ``u0..``).
    dt : float, optional
        The sampling time of an array of gains (a design carries its own);
        without one the axis is in samples.
    title, path, ax, fig
        As in :func:`plot_response`; ``ax`` needs ``m p`` axes.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        Designs of different sizes, labels that do not fit, an MRAC design
        (no preview gains) or ``ax`` with the wrong number of axes.

    Examples
    --------
    >>> import matplotlib.pyplot as plt
    >>> import previewctl as pc
    >>> from previewctl import plots
    >>> heli = pc.models.helicopter()
    >>> fig = plots.plot_preview_gains(pc.design_preview(heli, Q=20, R=1, horizon=10),
    ...                                output_labels=["theta", "psi"], input_labels=["dv_p", "dv_y"])
    >>> [ax.get_title() for ax in fig.axes]
    ['theta -> dv_p', 'psi -> dv_p', 'theta -> dv_y', 'psi -> dv_y']
    >>> plt.close(fig)
    """
    output_labels = _design_names(designs, "output_names", output_labels)
    input_labels = _design_names(designs, "input_names", input_labels)
    items = designs.items() if isinstance(designs, Mapping) else [("", designs)]
    gains = {str(name): preview_gains(d) for name, d in items}
    shapes = {g.shape[1:] for g, _ in gains.values()}
    if len(shapes) != 1:
        raise ValueError(f"the designs have different (m, p): {sorted(shapes)}")
    ((m, p),) = shapes
    fig, axes = target_axes(m, p, ax=ax, fig=fig, path=path, width=4.0 + 3.2 * p, row_height=2.3)
    styles = _styles(dict.fromkeys(gains))  # type: ignore[arg-type]
    for j in range(m):
        for q in range(p):
            a = axes[j * p + q]
            for name, (Kd, step) in gains.items():
                step = step if step is not None else dt
                look = np.arange(Kd.shape[0]) * (step if step is not None else 1.0)
                a.plot(look, Kd[:, j, q], marker="." if Kd.shape[0] <= 60 else None, label=name or None,
                       **styles[name])
            a.axhline(0.0, color="0.6", linewidth=0.7, zorder=0)
            a.grid(True, alpha=0.3)
            out = _label(output_labels, "y", q, p, "output") if p > 1 or output_labels else "y"
            inp = _label(input_labels, "u", j, m, "input") if m > 1 or input_labels else "u"
            a.set_title(f"{out} -> {inp}", fontsize="medium")
            if j == m - 1:
                has_dt = all(st is not None for _, st in gains.values()) or dt is not None
                a.set_xlabel("look-ahead [s]" if has_dt else "look-ahead [samples]")
            if q == 0:
                a.set_ylabel("preview gain Kd")
    if any(name for name in gains):
        _legend(axes[p - 1])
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
    ax: Any = None,
    fig: Any = None,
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
        Axis label with the unit (default: the channel's name and unit, as
        the design model carries them, else ``y0``, ``u0``, ``e0``).
    title, path, ax, fig
        As in :func:`plot_response`. Diverged members are counted in the legend.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    TypeError
        ``result`` is not a :class:`~previewctl.simulation.BatchResult`.
    ValueError
        A bad ``key`` or ``channel``.

    Examples
    --------
    >>> import numpy as np
    >>> import previewctl as pc
    >>> from previewctl import plots
    >>> servo = pc.models.servomechanism()
    >>> from previewctl.simulation import PlantBatch, simulate_batch
    >>> plants = PlantBatch.from_systems([pc.models.servomechanism(stiffness=k) for k in (1.0, 1.25, 1.5)])
    >>> res = simulate_batch(plants, pc.design_preview(servo, Q=20, R=1, horizon=7), np.ones(100))
    >>> fig = plots.plot_batch(res, fig=plots.new_figure(figsize=(8.0, 6.0), managed=False))
    >>> len(fig.axes[0].lines) >= 3  # one line per member
    True
    """
    if not isinstance(result, BatchResult):
        raise TypeError(f"result must be a BatchResult, got {type(result).__name__}")
    if key not in ("y", "u", "e"):
        raise ValueError(f"key must be 'y', 'u' or 'e', got {key!r}")
    data = getattr(result, key)
    if not 0 <= channel < data.shape[2]:
        raise ValueError(f"channel must be in 0..{data.shape[2] - 1}, got {channel}")
    given = ax is not None
    fig, (ax,) = _new_figure(1, row_height=3.6, ax=ax, fig=fig, path=path)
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
    named = result.label(key, channel)
    ax.set_ylabel(label or (f"error y - r: {named}" if key == "e" and named else named) or f"{key}{channel}")
    ax.set_xlim(0.0, float(t[-1]) if t.size > 1 else 1.0)
    _legend(ax)
    return _finish(fig, title, path, on=ax if given else None)
