"""``previewctl sweep CAMPAIGN --out STORE`` and ``previewctl sweep report STORE``.

``sweep CAMPAIGN`` runs the campaign on this machine's cores (worker processes forked from the
command's, or in its own process when the work is small), on a Dask LocalCluster (``--execution
dask``, ``--workers``) or on the cluster of ``--scheduler``, prints the progress (cases per
second, time left) and writes ``STORE/report.md``; a rerun resumes. ``sweep report STORE``
rebuilds the report from a store. A bad campaign file or store is a usage error (exit code 2, the
message names the key); a scheduler that does not answer exits with code 1.
"""

from __future__ import annotations

import contextlib
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path

import click

from ..errors import ConfigError

__all__ = ["sweep"]

#: seconds between two progress lines when stderr is not a terminal (a log file: no carriage returns)
LOG_EVERY = 5.0
#: whether the last ``sweep`` command of this process finished: its store written and closed, its lock
#: released, its workers or cluster gone (``previewctl.cli.main`` then ends the process at once)
finished = False


class _RunByDefault(click.Group):
    """A group whose first argument, when it is not a subcommand, is the campaign of ``run``."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        if args and args[0] not in self.commands and args[0] not in ("-h", "--help"):
            args = ["run", *args]
        return super().parse_args(ctx, args)


@click.group("sweep", cls=_RunByDefault, invoke_without_command=False)
def sweep() -> None:
    """Robustness campaigns: previewctl sweep CAMPAIGN.toml --out STORE, or sweep report STORE.

    A campaign (see docs/campaigns.md and examples/campaign_*.toml) draws plant variants,
    runs each under every design it compares on Dask distributed, and writes one Parquet row
    per case under STORE, then STORE/report.md. A rerun skips the cases already stored.
    """


@sweep.command("run")
@click.argument("campaign", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "--out",
    "store",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="The store directory (created; a store of the same campaign is resumed).",
)
@click.option(
    "--scheduler",
    default=None,
    metavar="tcp://HOST:PORT",
    help="A running Dask scheduler; default: a LocalCluster on this machine's cores.",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=None,
    help="Workers (default: the cores): a LocalCluster of N, or N forked ones with --execution pool.",
)
@click.option(
    "--task-size",
    type=click.IntRange(min=1),
    default=None,
    help=(
        'Cases per task (default: [execution] task_size; "auto": 1024 cases of a fixed design, '
        "about 20000 samples of an adaptive one)."
    ),
)
@click.option(
    "--execution",
    type=click.Choice(["auto", "dask", "pool", "process"]),
    default="auto",
    show_default=True,
    help=(
        "Where the tasks run: auto (without --scheduler or --workers: on worker processes forked from this "
        "one, or in this process when the estimated work is below what they would save; said on stderr), "
        "dask, pool (forked workers, Linux) or process (this process only)."
    ),
)
@click.option("--fresh", is_flag=True, help="Delete the store's rows first and run every case.")
@click.option("--no-report", is_flag=True, help="Do not write report.md and the figures.")
@click.option(
    "--timeout",
    type=click.FloatRange(min=0.1),
    default=10.0,
    show_default=True,
    help="Seconds to wait for --scheduler.",
)
@click.option(
    "--wait-workers",
    type=click.FloatRange(min=0.0),
    default=60.0,
    show_default=True,
    help="Seconds to wait for a first worker of a cluster that has none yet.",
)
def run_cmd(
    campaign: Path,
    store: Path,
    scheduler: str | None,
    workers: int | None,
    task_size: int | None,
    fresh: bool,
    no_report: bool,
    timeout: float,
    wait_workers: float,
    execution: str,
) -> None:
    """Run CAMPAIGN (a TOML file) and write its rows and report under --out."""
    global finished
    finished = False
    _require_campaign_extra()
    if scheduler is not None:
        _check_scheduler(scheduler)
    from .execute import Progress, run_campaign, tune_memory
    from .report import write_report
    from .spec import load_campaign

    tune_memory()  # this process runs tasks (in process) and writes parts, nothing else

    try:
        spec = load_campaign(campaign)
    except ConfigError as exc:
        raise click.BadParameter(str(exc), param_hint="CAMPAIGN") from None

    t0 = time.perf_counter()
    tty = sys.stderr.isatty()
    last = [0.0]

    def show(p: Progress) -> None:
        if tty:  # one line rewritten in place on a terminal
            click.echo(f"\r{p}", nl=False, err=True)
        elif p.done == p.total or time.perf_counter() - last[0] >= LOG_EVERY:  # a log file: a line at times
            last[0] = time.perf_counter()
            click.echo(str(p), err=True)

    try:
        with _warnings_as_lines():
            result = run_campaign(
                spec,
                store,
                scheduler=scheduler,
                n_workers=workers,
                task_size=task_size,
                fresh=fresh,
                progress=show,
                timeout=timeout,
                wait_workers=wait_workers,
                notify=lambda note: click.echo(note, err=True),
                execution=execution,  # type: ignore[arg-type]
            )
    except ConfigError as exc:  # a store of another campaign, locked, damaged; a campaign too large
        click.echo(f"error: {exc}", err=True)
        raise click.exceptions.Exit(2) from None
    except (ConnectionError, RuntimeError) as exc:  # no scheduler; tasks that failed (rows kept)
        click.echo(f"\nerror: {exc}", err=True)
        raise click.exceptions.Exit(1) from None
    except KeyboardInterrupt:
        click.echo(
            f"\ninterrupted: the finished tasks are stored in {store}; rerun the same command to "
            "finish the campaign",
            err=True,
        )
        raise click.exceptions.Exit(130) from None
    if tty:
        click.echo("", err=True)
    wall = time.perf_counter() - t0
    where = {"process": "in this process", "pool": f"on {result.workers} forked workers"}.get(
        result.execution, f"on {result.workers} workers"
    )
    click.echo(
        f"{result.ran} cases run, {result.skipped} already stored, {result.total} in all"
        + (
            f"; {result.ran / wall:.1f} cases/s {where} over {wall:.1f} s from start to end "
            f"({result.start_up:.1f} s of start-up)"
            if result.ran
            else ""
        )
    )
    if not no_report:
        with _warnings_as_lines():
            click.echo(f"wrote {write_report(store)}")
    finished = True


@sweep.command("report")
@click.argument("store", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--worst",
    type=click.IntRange(min=0),
    default=None,
    help="Worst cases per metric and design to re-simulate (default: [metrics] worst).",
)
def report_cmd(store: Path, worst: int | None) -> None:
    """Rebuild STORE/report.md, the worst cases' traces and the figures from the stored rows."""
    from .report import write_report

    try:
        with _warnings_as_lines():
            path = write_report(store, worst=worst)
    except (FileNotFoundError, ConfigError) as exc:  # not a store, no rows, a damaged campaign.json
        click.echo(f"error: {exc}", err=True)
        raise click.exceptions.Exit(2) from None
    click.echo(f"wrote {path}")


@contextlib.contextmanager
def _warnings_as_lines() -> Iterator[None]:
    """The store's warnings (a damaged part, duplicate rows) as one line each on stderr."""
    from .store import StoreWarning

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", StoreWarning)
        try:
            yield
        finally:
            seen: set[str] = set()
            for w in caught:
                text = str(w.message)
                if issubclass(w.category, StoreWarning) and text not in seen:
                    seen.add(text)
                    click.echo(f"warning: {text}", err=True)
                elif not issubclass(w.category, StoreWarning):
                    warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


def _require_campaign_extra() -> None:
    """A usage error (exit 2, nothing written) naming the install command when Dask or pyarrow is missing."""
    import importlib.util

    missing = [name for name in ("distributed", "pyarrow") if importlib.util.find_spec(name) is None]
    if missing:
        raise click.UsageError(
            f"previewctl sweep needs {' and '.join(missing)} (the campaign extra): "
            "pip install 'previewctl[campaign]'"
        )


def _check_scheduler(address: str) -> None:
    """A usage error unless ``address`` looks like a Dask scheduler address (``tcp://HOST:PORT``)."""
    import re

    if not re.fullmatch(r"(tcp|tls|ucx|inproc|ws|wss)://[^\s/:]+(:\d{1,5})?/?|[^\s/:]+:\d{1,5}", address):
        raise click.BadParameter(
            f"{address!r} is not a scheduler address; give tcp://HOST:PORT (or HOST:PORT)",
            param_hint="'--scheduler'",
        )
