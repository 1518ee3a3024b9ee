"""The summary of a campaign store: per controller, the stability rate, the quantiles, the worst cases.

:func:`summarize` reads the rows; :func:`write_report` writes ``report.md`` with the tables,
re-simulates the ``worst`` worst cases of each metric and controller (one
:func:`~previewctl.simulate` each, stored with their traces in ``worst/traces.parquet``) and
draws the figures: the empirical CDF of each metric per controller, a stability map over the
first two uncertain parameters, and the worst cases' responses.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._validation import FloatArray
from ..system import axis_label
from .metrics import kind_columns
from .store import read_cases, read_info, write_atomic

__all__ = ["QUANTILES", "ControllerSummary", "summarize", "write_report"]

#: the quantiles of each metric the report gives (over the cases that ran to the end: ok or unsettled)
QUANTILES: tuple[float, ...] = (0.05, 0.5, 0.95)


@dataclass(frozen=True)
class ControllerSummary:
    """The cases of one design.

    Attributes
    ----------
    design : str
    cases, stable, unsettled, diverged, failed : int
        ``stable`` counts the ``ok`` rows, ``failed`` the ``design_failed`` and ``failed`` ones.
    quantiles : dict of str to tuple of float
        Per metric, the :data:`QUANTILES` and the maximum over the cases that ran to the end
        (``ok`` and ``unsettled``; the finite values).
    worst : dict of str to list of (case_id, value)
        Per metric, the largest values, worst first.
    unstable : int
        The ``unstable`` rows: run to the end within the bound, but the closed loop's spectral radius
        exceeds 1 (:attr:`~previewctl.simulation.BatchResult.unstable` without a divergence).
    max_radius : float
        The largest ``closed_loop_radius`` of the design's cases (NaN when none is known: the
        adaptive designs whose feedback gains move, MRAC, APC with ``adapt="all"`` and the
        self-tuning controller; APC's default ``adapt="preview"`` keeps its design's loop).
    """

    design: str
    cases: int
    stable: int
    unsettled: int
    diverged: int
    failed: int
    quantiles: dict[str, tuple[float, ...]]
    worst: dict[str, list[tuple[int, float]]]
    unstable: int = 0
    max_radius: float = float("nan")

    @property
    def stability_rate(self) -> float:
        return self.stable / self.cases if self.cases else float("nan")


def _metrics(table: Any) -> list[str]:
    names = list(table.column_names)
    return names[names.index("divergence_time") + 1 : names.index("error")]


def _kind_columns(table: Any) -> list[str]:
    """The columns the designs' kinds declare (``Kind.columns``): the ones after ``error``."""
    names = list(table.column_names)
    return names[names.index("error") + 1 :]


def _kind_lines(table: Any, docs: dict[str, str]) -> list[str]:
    """The report's section on the kinds' own columns: per design and column, q50, q95 and max over the
    cases that have a value (a constrained law's violations and solver iterations)."""
    extra = _kind_columns(table)
    if not extra:
        return []
    cols = table.to_pydict()
    design = np.array(cols["design"], dtype=object)
    lines = [
        "",
        "## The kinds' own columns",
        "",
        "Declared by the designs' kinds (`Kind.columns`), over the cases that have a value (every case "
        "that was simulated, diverged ones included).",
        "",
        "| design | column | q50 | q95 | max | cases | what |",
        "|---|---|---|---|---|---|---|",
    ]
    for lab in dict.fromkeys(cols["design"]):
        for c in extra:
            v = np.array(cols[c], dtype=float)[design == lab]
            v = v[np.isfinite(v)]
            if v.size:
                q50, q95 = np.quantile(v, (0.5, 0.95))
                cells = " | ".join(_fmt(float(x)) for x in (q50, q95, v.max()))
                lines.append(f"| {lab} | {c} | {cells} | {v.size} | {docs.get(c, '')} |")
    return lines


def summarize(store: str | Path, *, worst: int = 3) -> list[ControllerSummary]:
    """The per-design summary of the rows of ``store`` (in the order of the designs)."""
    return _summarize(read_cases(store), worst)


def _summarize(table: Any, worst: int) -> list[ControllerSummary]:
    cols = table.to_pydict()
    names = _metrics(table)
    design = np.array(cols["design"], dtype=object)
    index = np.array(cols["design_index"])
    status = np.array(cols["status"], dtype=object)
    case = np.array(cols["case_id"])
    radius = np.array(cols["closed_loop_radius"], dtype=float)
    out = []
    for i in np.unique(index):
        sel = index == i
        ok = sel & (status == "ok")
        q: dict[str, tuple[float, ...]] = {}
        w: dict[str, list[tuple[int, float]]] = {}
        for m in names:
            v = np.array(cols[m], dtype=float)
            good = sel & _finished(status, m) & np.isfinite(v)
            vals = v[good]
            q[m] = (
                (*(float(x) for x in np.quantile(vals, QUANTILES)), float(vals.max()))
                if vals.size
                else ((np.nan,) * (len(QUANTILES) + 1))
            )
            order = np.argsort(-vals, kind="stable")[:worst]
            w[m] = [(int(case[good][j]), float(vals[j])) for j in order]
            if m == "settling_time":  # the cases that never settle are the worst: "not settled", not a time
                loose = case[sel & (status == "unsettled")][:worst]
                w[m] = ([(int(c), float("inf")) for c in loose] + w[m])[:worst]
        out.append(
            ControllerSummary(
                design=str(design[sel][0]),
                cases=int(sel.sum()),
                stable=int(ok.sum()),
                unsettled=int((sel & (status == "unsettled")).sum()),
                diverged=int((sel & (status == "diverged")).sum()),
                failed=int((sel & ((status == "failed") | (status == "design_failed"))).sum()),
                quantiles=q,
                worst=w,
                unstable=int((sel & (status == "unstable")).sum()),
                max_radius=float(np.nanmax(radius[sel])) if np.isfinite(radius[sel]).any() else np.nan,
            )
        )
    return out


def _store_problems(table: Any) -> list[str]:
    """The report's lines on what :func:`~.store.read_cases` flagged: damaged parts, duplicate rows."""
    meta = table.schema.metadata or {}
    dup = int(meta.get(b"previewctl.duplicate_rows", b"0"))
    damaged = int(meta.get(b"previewctl.damaged_parts", b"0"))
    out = []
    if damaged:
        out.append(
            f"**{damaged} damaged parts** (checksum or size wrong) are left out of this report; a rerun of "
            "the sweep moves them to `damaged/` and runs their cases again."
        )
    if dup:
        out.append(
            f"**{dup} duplicate rows**: cases stored more than once (each is counted once here); other "
            "Parquet readers of `cases/` see them all."
        )
    return [*out, ""] if out else []


def _fmt(x: float) -> str:
    if x == float("inf"):
        return "not settled"
    return "-" if not np.isfinite(x) else f"{x:.4g}"


def _resimulate(plan: Any, case_id: int, params: FloatArray) -> Any:
    """One case again, through :func:`~previewctl.simulate` (flagged on divergence)."""
    from ..simulation import simulate

    d_index, variant = plan.split(case_id)
    values = plan.values(params)
    sysm = plan.plant(values)
    ctrl = plan.designs[d_index] if plan.designs[d_index] is not None else plan.design(d_index, sysm)
    exo = plan.exogenous(values, variant)
    if plan.spec.designs[d_index].batch:  # a fixed law: positional from zero, as the batch kernel runs it
        exo["start"] = "positional"
    return simulate(sysm, ctrl, plan.reference(values), on_divergence="flag", **exo)


def _plan(info: dict[str, Any]) -> Any:
    """The plan and parameter table of the store's campaign (from campaign.json's description)."""
    from .plan import make_plan
    from .spec import parse_campaign

    return make_plan(parse_campaign(info["description"]))


def _traces(
    store: Path, summaries: list[ControllerSummary], planned: Any
) -> dict[tuple[str, str], list[Any]]:
    """Re-simulate the worst cases and write ``worst/traces.parquet`` (one row per case and sample)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    plan, params = planned
    rows: dict[str, list[Any]] = {
        k: [] for k in ("design", "metric", "rank", "case_id", "t", "channel", "y", "r", "u")
    }
    runs: dict[tuple[str, str], list[Any]] = {}
    cache: dict[int, Any] = {}
    for s in summaries:
        for m, cases in s.worst.items():
            for rank, (cid, _) in enumerate(cases):
                if cid not in cache:
                    cache[cid] = _resimulate(plan, cid, params[cid % plan.variants])
                res = cache[cid]
                runs.setdefault((s.design, m), []).append((cid, res))
                for ch in range(res.y.shape[1]):
                    k = res.t.size
                    rows["design"] += [s.design] * k
                    rows["metric"] += [m] * k
                    rows["rank"] += [rank] * k
                    rows["case_id"] += [cid] * k
                    rows["channel"] += [ch] * k
                    rows["t"] += res.t.tolist()
                    rows["y"] += res.y[:, ch].tolist()
                    rows["r"] += res.r[:, ch].tolist()
                    rows["u"] += res.u[:, min(ch, res.u.shape[1] - 1)].tolist()
    (store / "worst").mkdir(exist_ok=True)
    sink = pa.BufferOutputStream()
    pq.write_table(pa.Table.from_pydict(rows), sink)
    write_atomic(store / "worst" / "traces.parquet", sink.getvalue().to_pybytes())
    return runs


#: the unit of each metric, from the output's unit ``{y}`` and the input's ``{u}`` (s: seconds)
METRIC_UNITS: dict[str, str] = {
    "iae": "{y}·s",
    "ise": "{y}²·s",
    "itae": "{y}·s²",
    "iae_sum": "{y}",
    "overshoot_pct": "%",
    "undershoot_pct": "%",
    "rise_time": "s",
    "settling_time": "s",
    "peak": "{y}",
    "max_abs_error": "{y}",
    "final_abs_error": "{y}",
    "max_abs_u": "{u}",
    "u_energy": "{u}²·s",
}


def _channel_units(plan: Any) -> tuple[str, str]:
    """The first output's and the first input's unit (the model's ``units``; "units of y" without)."""
    sysm = plan.nominal
    y, u = sysm.output_labels[0], sysm.input_labels[0]
    return sysm.units.get(y) or f"units of {y}", sysm.units.get(u) or f"units of {u}"


def metric_label(name: str, y_unit: str, u_unit: str) -> str:
    """``"iae [rad·s]"``: a metric's axis label with its unit from the model's output and input units."""
    return f"{name} [{METRIC_UNITS.get(name, '-').format(y=y_unit, u=u_unit)}]"


#: the units of the built-in models' parameters (the servo is normalized: its parameters have none;
#: the helicopter's are Table 4's, SI; the cart-table's CoM height and gravity), by model and key
PARAMETER_UNITS: dict[str, dict[str, str]] = {
    "servo": {"stiffness": "-", "inertia_motor": "-", "inertia_load": "-", "input_gain": "-"},
    "helicopter": {"k_pp": "N/V", "k_yy": "N/V", "k_yp": "N·m/V", "k_py": "N·m/V", "J_p": "kg·m²",
                   "J_y": "kg·m²", "c_p": "kg·m²/s", "c_y": "kg·m²/s", "m": "kg", "l": "m", "h": "m",
                   "R_c": "m", "g": "m/s²"},
    "cart_table": {"zc": "m", "g": "m/s²"},
}


def parameter_label(column: str, plan: Any) -> str:
    """``"plant.zc [m]"``: a sampled parameter's axis label with its unit (``[-]`` for a ratio, a
    relative perturbation or a normalized model's parameter; ``units of ...`` where the model gives none)."""
    spec = plan.spec
    y_unit, u_unit = _channel_units(plan)
    table, _, key = column.partition(".")
    unit = "-"
    if table == "plant":
        if key == "hold_scale":
            unit = "-"
        elif key == "dt":
            unit = "s"
        elif "[" in key:  # a matrix entry's perturbation: relative (a ratio) or absolute (the entry's units)
            matrix = key.split("[")[0]
            mode = next((p.mode for p in spec.plant.perturbations if p.matrix == matrix), "relative")
            unit = "-" if mode == "relative" else f"units of {key}"
        else:
            unit = PARAMETER_UNITS.get(spec.plant.model, {}).get(key, "-")
    elif key == "time":
        unit = "s"
    elif table == "reference":
        unit = f"{y_unit}/s" if key == "slope" else y_unit
    elif table == "disturbance":
        unit = u_unit if spec.disturbance.get("kind", "input") == "input" else "units of d"
    elif table == "noise":
        unit = y_unit if key == "std" else "units of x"
    return f"{column} [{unit}]"


def _finished(status: Any, metric: str) -> Any:
    """The cases whose ``metric`` counts: run to the end (ok, unsettled); settled only for settling_time."""
    if metric == "settling_time":
        return status == "ok"
    return (status == "ok") | (status == "unsettled")


def ecdf_figure(table: Any, names: list[str], units: tuple[str, str]) -> Any:
    """The empirical CDF of each metric per design, over *all* the design's cases: a curve rises by
    ``1 / cases`` per finished case and ends at the fraction that finished (the rest, failed,
    diverged, unstable or not settled, is named in the legend)."""
    import matplotlib.pyplot as plt

    cols = table.to_pydict()
    design = np.array(cols["design"], dtype=object)
    status = np.array(cols["status"], dtype=object)
    labels = list(dict.fromkeys(cols["design"]))
    fig, axes = plt.subplots(1, len(names), figsize=(4.4 * len(names), 3.6), squeeze=False)
    for ax, m in zip(axes[0], names, strict=True):
        v = np.array(cols[m], dtype=float)
        for lab in labels:
            sel = design == lab
            n = int(sel.sum())
            x = np.sort(v[sel & _finished(status, m) & np.isfinite(v)])
            rest = n - x.size
            what = "not settled or not run to the end" if m == "settling_time" else "not run to the end"
            if x.size:
                ax.step(
                    np.concatenate([[x[0]], x]),
                    np.arange(0, x.size + 1) / n,
                    where="post",
                    label=f"{lab}: {x.size} of {n}" + (f" ({rest} {what})" if rest else ""),
                )
            else:
                ax.plot([], [], label=f"{lab}: none of {n} ({what})")
        finite = v[np.isfinite(v) & (v > 0)]
        if finite.size and finite.max() > 100 * finite.min():
            ax.set_xscale("log")  # heavy tails: decades on one axis
        ax.set_ylim(0, 1.02)
        ax.set_xlabel(metric_label(m, *units))
        ax.set_ylabel("fraction of all cases [-]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def stability_figure(table: Any, params: list[str], plan: Any) -> Any:
    """The stable fraction of the cases along every sampled parameter (ten bins of equal counts), one
    curve per design: which parameters the stability depends on (each axis with the parameter's unit,
    :func:`parameter_label`)."""
    import matplotlib.pyplot as plt

    cols = table.to_pydict()
    design = np.array(cols["design"], dtype=object)
    status = np.array(cols["status"], dtype=object)
    labels = list(dict.fromkeys(cols["design"]))
    fig, axes = plt.subplots(1, len(params), figsize=(4.0 * len(params), 3.4), squeeze=False, sharey=True)
    for ax, c in zip(axes[0], params, strict=True):
        x = np.array(cols[c], dtype=float)
        edges = np.unique(np.quantile(x, np.linspace(0, 1, 11)))
        for lab in labels:
            sel = design == lab
            if edges.size < 2:  # a parameter with one value (a grid of one point)
                ax.plot([x[sel][0]], [np.mean(status[sel] == "ok")], "o", label=lab)
                continue
            k = np.clip(np.searchsorted(edges, x[sel], side="right") - 1, 0, edges.size - 2)
            ok = status[sel] == "ok"
            frac = [ok[k == j].mean() if np.any(k == j) else np.nan for j in range(edges.size - 1)]
            ax.plot(0.5 * (edges[1:] + edges[:-1]), frac, "o-", ms=3, label=lab)
        ax.set_xlabel(parameter_label(c, plan))
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("stable fraction of the cases [-]")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def worst_figure(runs: dict[tuple[str, str], list[Any]], metric: str, plan: Any) -> Any:
    """The worst cases of ``metric`` per design: the output with the reference, and the input (its
    saturation limits dashed), on one time axis."""
    import matplotlib.pyplot as plt

    sysm = plan.nominal
    y_name, u_name = sysm.output_labels[0], sysm.input_labels[0]
    keys = [k for k in runs if k[1] == metric]
    fig, axes = plt.subplots(2 * len(keys), 1, figsize=(7.5, 2.2 * 2 * len(keys)), squeeze=False, sharex=True)
    styles = ["-", "--", ":", "-."]
    sat = plan.spec.saturation
    for i, key in enumerate(keys):
        ay, au = axes[2 * i, 0], axes[2 * i + 1, 0]
        for j, (cid, res) in enumerate(runs[key]):
            ls = styles[j % len(styles)]
            ay.plot(res.t, res.y[:, 0], ls, lw=1.2, label=f"case {cid}")
            au.plot(res.t, res.u[:, 0], ls, lw=1.0, label=f"case {cid}")
        if runs[key]:
            ay.plot(runs[key][0][1].t, runs[key][0][1].r[:, 0], "k", lw=0.8, alpha=0.6, label="r")
        for bound in (sat.get("u_min"), sat.get("u_max")):
            if isinstance(bound, int | float):
                au.axhline(bound, color="k", lw=0.7, ls="--", alpha=0.6)
        ay.set_title(f"{key[0]}: worst {metric}", fontsize=9)
        ay.set_ylabel(axis_label(y_name, sysm.units.get(y_name) or f"units of {y_name}"))
        au.set_ylabel(axis_label(u_name, sysm.units.get(u_name) or f"units of {u_name}"))
        ay.legend(fontsize=7)
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    return fig


def _figures(
    store: Path, table: Any, names: list[str], runs: dict[tuple[str, str], list[Any]], plan: Any
) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .._atomic import savefig

    figdir = store / "figures"
    figdir.mkdir(exist_ok=True)
    made = [("ecdf", ecdf_figure(table, names, _channel_units(plan)))]
    params = [
        c for c in table.column_names if c.split(".")[0] in ("plant", "reference", "disturbance", "noise")
    ]
    if params:
        made.append(("stability_map", stability_figure(table, params, plan)))
    if runs:
        made.append(("worst_cases", worst_figure(runs, names[0], plan)))
    out = []
    for name, fig in made:
        out.append(savefig(fig, figdir / f"{name}.png", dpi=110))
        plt.close(fig)
    return out


def write_report(store: str | Path, *, worst: int | None = None, figures: bool = True) -> Path:
    """Write ``STORE/report.md`` (and the worst cases' traces and the figures) from the stored rows.

    ``worst`` defaults to the campaign's ``[metrics] worst``.
    """
    root = Path(store)
    table = read_cases(root)
    info = read_info(root) or {}
    n_worst = int(info["description"].get("metrics", {}).get("worst", 3)) if worst is None else worst
    summaries = _summarize(table, n_worst)
    names = _metrics(table)
    lines = [
        f"# Campaign {info['name']!r}",
        "",
        f"{table.num_rows} of {info['cases']} cases stored ({info['variants']} plant variants x "
        f"{len(info['designs'])} designs); fingerprint `{info['fingerprint']}`.",
        "",
        *_store_problems(table),
        "## Stability",
        "",
        "A case is stable when its run stays within divergence_bound, its closed loop's spectral radius "
        "(known for a fixed design, and for APC adapting only its preview gains) is at most 1 and its "
        "error over the last 10 % of the samples stays within stable_band x max |r|; unsettled when it "
        "stays bounded only; unstable when it stays within the bound although the radius exceeds 1 (a "
        "run too short to blow up). max radius: the largest closed-loop spectral radius of the design's "
        "cases (- where the feedback gains adapt).",
        "",
        "| design | cases | stable | rate | unsettled | unstable | diverged | failed | max radius |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        lines.append(
            f"| {s.design} | {s.cases} | {s.stable} | {100 * s.stability_rate:.1f} % | {s.unsettled} | "
            f"{s.unstable} | {s.diverged} | {s.failed} | {_fmt(s.max_radius)} |"
        )
    qs = " | ".join(f"q{int(100 * q)}" for q in QUANTILES)
    for m in names:
        lines += [
            "",
            f"## {m}",
            "",
            "Quantiles over the cases run to the end (stable and unsettled).",
            "",
            f"| design | {qs} | max | worst cases (case_id: value) |",
            "|---|" + "---|" * (len(QUANTILES) + 2),
        ]
        for s in summaries:
            w = ", ".join(f"{c}: {_fmt(v)}" for c, v in s.worst[m])
            lines.append(f"| {s.design} | " + " | ".join(_fmt(x) for x in s.quantiles[m]) + f" | {w} |")
    planned = _plan(info)
    plan = planned[0]
    lines += _kind_lines(table, {c.name: c.doc for c in kind_columns(plan.spec.designs)})
    if n_worst and table.num_rows:
        runs = _traces(root, summaries, planned)
        lines += [
            "",
            f"The {n_worst} worst cases of each metric and design are re-simulated with their traces in "
            "`worst/traces.parquet`.",
        ]
    else:
        runs = {}
    if figures and names:
        figs = _figures(root, table, names, runs, plan)
        lines += ["", "## Figures", ""] + [f"![{f.stem}](figures/{f.name})" for f in figs]
    path = root / "report.md"
    write_atomic(path, ("\n".join(lines) + "\n").encode())
    return path
