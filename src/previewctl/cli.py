"""The ``previewctl`` command line.

Exit codes: 0 success, 2 usage or configuration error (including a file
that cannot be read or written), 1 design or simulation failure (the reason
on stderr), 130 interrupted (Ctrl-C), 143 terminated (SIGTERM). Every file
is written atomically (:mod:`previewctl._atomic`); docs/reliability.md.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Iterator, MutableMapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, cast

import click
import numpy as np

from . import _atomic
from ._signals import extension_imports_held
from ._version import __version__
from .design import design_preview, minimal_gamma
from .design.assumptions import check_assumptions
from .errors import ConfigError, DesignError, SizeLimitError
from .models import SERVO_PAPER, servomechanism
from .options import Form
from .simulation import SimulationError, SimulationResult, simulate

if TYPE_CHECKING:
    from .config import Config, UserDesign

__all__ = ["main"]


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="previewctl")
def cli() -> None:
    """Discrete-time preview control: LQ and H-infinity preview design."""


@cli.command("example")
@click.argument("name", type=click.Choice(["servo"]))
@click.option(
    "--form", "form_name", type=click.Choice(["integral", "plain"]), default="integral", show_default=True
)
@click.option("--horizon", type=click.IntRange(min=0), default=SERVO_PAPER.horizon, show_default=True)
@click.option("--json-out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write the gains as JSON to this file.")
def example(name: str, form_name: str, horizon: int, json_out: Path | None) -> None:
    """Design the paper's servomechanism preview controllers and print them.

    Checks the assumptions H1-H3, designs the LQ and the H-infinity preview
    controllers with the paper's weights (Q = 20, R = 1, gamma = 27.36),
    finds the minimal gamma, and compares the structured route with the
    augmented Riccati solve.
    """
    from .config import gains_dict

    form = cast(Form, form_name)
    servo = servomechanism()
    Q, R, g = SERVO_PAPER.Q, SERVO_PAPER.R, SERVO_PAPER.gamma
    click.echo(f"Servomechanism of section 4.1: {servo!r}")
    click.echo(str(check_assumptions(servo, Q=Q, R=R, horizon=horizon, form=form)))
    out: dict[str, Any] = {}
    with np.printoptions(precision=5, suppress=True, linewidth=100):
        for label, gamma in (("LQ", None), (f"H-infinity, gamma = {g}", g)):
            ctrl = design_preview(servo, Q=Q, R=R, horizon=horizon, gamma=gamma, form=form)
            ref = design_preview(servo, Q=Q, R=R, horizon=horizon, gamma=gamma, form=form,
                                 method="augmented")
            k_s = np.hstack([ctrl.K_core, *ctrl.K_slots])
            k_a = np.hstack([ref.K_core, *ref.K_slots])
            diff = float(np.abs(k_s - k_a).max() / np.abs(k_a).max())
            click.echo(f"\n{label} preview controller, {form} form, h = {horizon}")
            click.echo(f"  Kx = {ctrl.Kx.ravel()}")
            if ctrl.Ki is not None:
                click.echo(f"  Ki = {ctrl.Ki.ravel()}")
            click.echo(f"  Kd = {ctrl.Kd.reshape(horizon + 1, -1).ravel()}")
            click.echo(f"  closed-loop spectral radius = {ctrl.spectral_radius:.6f}")
            click.echo(f"  structured vs augmented gains: largest relative difference {diff:.2e}")
            out["lq" if gamma is None else "hinf"] = gains_dict(ctrl) | {"augmented_rel_diff": diff}
        gmin = minimal_gamma(servo, Q=Q, R=R, horizon=horizon, form=form)
        click.echo(f"\nminimal feasible gamma for h = {horizon}: {gmin:.6g}")
        out["minimal_gamma"] = gmin
    if json_out is not None:
        _atomic.write_json(json_out, out)
        click.echo(f"gains written to {json_out}")


@cli.command("reproduce")
@click.argument("which", type=click.Choice(["servo", "helicopter", "all"]))
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("results"),
              show_default=True, help="Folder for the files (one subfolder per benchmark).")
def reproduce_cmd(which: str, out_dir: Path) -> None:
    """Reproduce section 4 of the paper: Tables 1-3 and Figures 2-3, beside the printed values.

    Writes OUT/<benchmark>/metrics.json, metrics.csv, the figures (PNG) and report.md.
    """
    from .reproduce import BENCHMARKS, reproduce, summary

    names = list(BENCHMARKS) if which == "all" else [which]
    total = sum(BENCHMARKS[n][2] for n in names)
    with click.progressbar(length=total, label="simulating", file=sys.stderr) as bar:
        def tick(message: str) -> None:
            bar.label = message
            bar.update(1)

        results, files = reproduce(which, out_dir, progress=tick)
    click.echo(summary(results))
    click.echo(f"wrote {len(files)} files under {out_dir}/ (see {out_dir}/<benchmark>/report.md)")


# -- a user's own system: previewctl design / simulate CONFIG -----------------------------
def _load(path: Path) -> Config:
    from .config import load_config

    try:
        return load_config(path)
    except ConfigError as exc:
        raise click.BadParameter(str(exc), param_hint="CONFIG") from None


def _echo_array(label: str, values: Any) -> None:
    """``label = [...]``, continuation lines aligned under the first entry."""
    click.echo(label + np.array2string(np.asarray(values), prefix=label))


def _echo_gains(cfg: Config, des: UserDesign) -> None:
    from .config import describe, design_dict

    gains = design_dict(cfg, des)
    click.echo(f"system: {cfg.model!r}" + (f" (model {cfg.system.model!r})" if cfg.system.model else ""))
    click.echo(f"design: {describe(cfg, des)}")
    with np.printoptions(precision=5, suppress=True, linewidth=100):
        for key in ("Kx", "Ki", "Kr"):
            if gains.get(key) is not None:
                _echo_array(f"  {key} = ", gains[key])
        if gains.get("Kd") is not None:
            Kd = np.array(gains["Kd"])
            click.echo(f"  Kd[0..{Kd.shape[0] - 1}], the preview gains on r(k), ..., r(k+h):")
            for i, u in enumerate(cfg.inputs):
                for j, y in enumerate(cfg.outputs):
                    _echo_array(f"    {u} <- {y}: ", Kd[:, i, j])
        if "closed_loop_poles" in gains:  # a kind of its own may not know its loop's poles
            poles = np.array([complex(re, im) for re, im in gains["closed_loop_poles"]])
            _echo_array("  closed-loop poles = ", poles)
            click.echo(f"  spectral radius = {gains['spectral_radius']:.6f}")
        if "estimator" in gains:  # output feedback: the filter's poles, the other half of the nominal loop's
            poles = np.array([complex(re, im) for re, im in gains["estimator"]["poles"]])
            _echo_array("  estimator poles = ", poles)


def _write_json(path: Path, data: Any) -> Path:
    return _atomic.write_json(path, data, allow_nan=False)


def _inputs(config: Path, cfg: Config | None = None) -> list[Path]:
    """The files a command reads: the config and a CSV reference it names."""
    sim = None if cfg is None else cfg.simulation
    return [config] + ([sim.reference_path] if sim is not None and sim.reference_path is not None else [])


@cli.command("design")
@click.argument("config", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--json-out", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write the gains as JSON to this file.")
def design_cmd(config: Path, json_out: Path | None) -> None:
    """Design the preview controller of a TOML CONFIG and print its gains.

    CONFIG has a [system] table (model = "servo" or "helicopter" with its
    parameters, or the matrices A, B, C, optional D, E, and dt; continuous =
    true discretizes with a zero-order hold), a [design] table (form, Q, R,
    horizon, gamma: a number, "minimal" with margin, or absent for LQ;
    method) and optionally [adaptive] (kind = "apc" or "mrac", Gamma, law,
    ...). Prints Kx, Ki, Kd, the closed-loop poles and the gamma used. See
    docs/cli.md and examples/*.toml.
    """
    from .config import design_dict, design_from_config

    if json_out is not None:
        _atomic.check_outputs([json_out], [config])
    cfg = _load(config)
    try:
        des = design_from_config(cfg)  # a DesignError propagates: exit code 1
    except ConfigError as exc:
        raise click.BadParameter(f"{config.name}: {exc}", param_hint="CONFIG") from None
    _echo_gains(cfg, des)
    if des.minimal_gamma is not None:
        click.echo(f"minimal feasible gamma = {des.minimal_gamma:.6g}")
    if json_out is not None:
        click.echo(f"gains written to {_write_json(json_out, design_dict(cfg, des))}")


#: runs of this many samples or more say on stderr that they are running and how long they took
LONG_RUN = 200_000


@contextlib.contextmanager
def _long_run(steps: int) -> Iterator[None]:
    """Say on stderr that a long run runs, and how long it took."""
    if steps < LONG_RUN:
        yield
        return
    _say(f"simulating {steps} samples ...")
    t0 = time.perf_counter()
    yield
    _say(f"simulated {steps} samples in {time.perf_counter() - t0:.1f} s")


_SIMULATE_FILES = ("gains.json", "metrics.json", "simulation.csv", "response.png", "overview.png",
                   "gains.png", "preview_gains.png")


def _figures(cfg: Config, des: UserDesign, runs: dict[str, SimulationResult], out_dir: Path,
             title: str) -> list[Path]:
    from . import plots

    outputs, inputs = cfg.labels()
    limits = {} if cfg.simulation is None else {"u_min": cfg.simulation.u_min, "u_max": cfg.simulation.u_max}
    files = [out_dir / "response.png", out_dir / "overview.png"]
    bounds = dict.fromkeys(runs, des.controller)  # the design's own limits, if its kind declares them
    plots.plot_response(runs, title=title, path=files[0], output_labels=outputs, limits=bounds)
    plots.plot_overview(runs, title=title, path=files[1], output_labels=outputs, input_labels=inputs,
                        limits=bounds, **limits)
    extra = des.spec.figures  # the kind's own figures (previewctl.kinds.Kind.figures)
    if "adaptive_gains" in extra or "redesigned_gains" in extra:
        files.append(out_dir / "gains.png")
        plots.plot_gains(runs, title=f"{title}: adaptive gains", path=files[-1],
                         input_labels=list(cfg.inputs),
                         design=des.controller if "adaptive_gains" in extra else None)
    if "preview_gains" in extra:  # the preview gains by input-output pair: initial and at the end of the run
        res = runs.get("plant", runs.get(""))
        gains: dict[str, Any] = {"initial": des.controller}
        if res is not None and "gains" in res.extra and len(res.extra["gains"]):
            gains["adapted (end of run)"] = plots.preview_gains(des.controller, res.extra["gains"][-1])[0]
        files.append(out_dir / "preview_gains.png")
        plots.plot_preview_gains(gains, output_labels=list(cfg.outputs), input_labels=list(cfg.inputs),
                                 dt=cfg.model.dt, title=f"{title}: preview gains", path=files[-1])
    return files


@cli.command("simulate")
@click.argument("config", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Directory for gains.json, metrics.json, simulation.csv and the figures "
                   "[default: results/<CONFIG's stem>].")
def simulate_cmd(config: Path, out_dir: Path | None) -> None:
    """Design the controller of a TOML CONFIG, simulate it and write metrics, CSV and figures.

    Besides the [system], [design] and [adaptive] tables of `previewctl
    design`, CONFIG has a [reference] (kind = "step", "ramp", "setpoints" or
    "csv"), [simulation] (duration or steps, x0) and optionally
    [disturbance], [noise], [saturation] and [plant] (a mismatched plant:
    the [system] keys that differ). Writes OUT/metrics.json (step_metrics of
    each output, the IAE sum), OUT/simulation.csv, OUT/gains.json and the
    figures response.png, overview.png (and gains.png for adaptive designs).
    """
    from .config import describe, design_dict, design_from_config, metrics_dict, summary_lines

    out_dir = Path("results") / config.stem if out_dir is None else out_dir
    _atomic.check_outputs([out_dir / f for f in _SIMULATE_FILES], [config])
    cfg = _load(config)
    _atomic.check_outputs([out_dir / f for f in _SIMULATE_FILES], _inputs(config, cfg))
    sim = cfg.simulation
    if sim is None:
        raise click.BadParameter(f"{config.name}: simulate needs a [reference] table (kind = \"step\", "
                                 "\"ramp\", \"setpoints\" or \"csv\")", param_hint="CONFIG")
    try:
        des = design_from_config(cfg)  # a DesignError propagates: exit code 1
        plant = cfg.model if sim.plant is None else sim.plant
        with _long_run(sim.steps):
            res = simulate(plant, des.controller, sim.reference, **sim.keywords())  # SimulationError: exit 1
    except ConfigError as exc:
        raise click.BadParameter(f"{config.name}: {exc}", param_hint="CONFIG") from None
    except SimulationError as exc:
        at = f"step {exc.step} (t = {exc.step * cfg.model.dt:g} s)"
        what = f"the closed loop diverged at {at}: {exc.reason}" if exc.result.diverged else exc.reason
        click.echo(f"simulation failed: {config.name}: {what}", err=True)
        raise click.exceptions.Exit(1) from None
    except DesignError:
        raise
    except ValueError as exc:
        raise click.BadParameter(f"{config.name}: the simulation rejected the configuration: {exc}",
                                 param_hint="CONFIG") from None
    runs = {"": res}
    if sim.plant is not None:
        # the same run on the design model beside it, for the figures only
        nominal = simulate(cfg.model, des.controller, sim.reference, **sim.keywords(), on_divergence="flag")
        runs = {"design model": nominal, "plant": res}
    metrics = metrics_dict(cfg, des, res)
    # written into a staging folder and moved in together (docs/reliability.md)
    if res.steps >= LONG_RUN:
        _say(f"writing {res.steps} rows of simulation.csv and the figures ...")
    with _atomic.staged_files(out_dir) as stage:
        staged = [_write_json(stage / "gains.json", design_dict(cfg, des)),
                  _write_json(stage / "metrics.json", metrics), stage / "simulation.csv"]
        res.to_csv(staged[-1], outputs=cfg.outputs, inputs=cfg.inputs)
        staged += _figures(cfg, des, runs, stage, f"{config.stem}\n{describe(cfg, des)}")
    files = [out_dir / p.name for p in staged]
    plant_name = {"design model": "the design model"}.get(metrics["plant"], f"a {metrics['plant']} plant")
    click.echo(f"{config.name}: {describe(cfg, des)}, on {plant_name}")
    click.echo(f"{res.steps} samples of {res.dt:g} s")
    for line in summary_lines(metrics):
        click.echo(line)
    click.echo("wrote " + ", ".join(str(p) for p in files))


@cli.command("tune")
@click.argument("config", type=click.Path(exists=True, dir_okay=False, path_type=Path), required=False)
@click.option("--port", type=click.IntRange(min=0, max=65535), default=8765, show_default=True,
              help="Port on 127.0.0.1 (0: any free port; a busy port falls back to a free one).")
@click.option("--no-browser", is_flag=True, help="Print the URL only; do not open a browser.")
def tune_cmd(config: Path | None, port: int, no_browser: bool) -> None:
    """Tune a design interactively in the browser: a local page over CONFIG (default: the servo).

    Every change of a control redesigns and re-simulates; Export gives the TOML
    that `previewctl simulate` reproduces and a Python snippet. The server
    listens on 127.0.0.1 only; the printed URL carries the session token.
    Ctrl-C stops it. See docs/tune.md.
    """
    from .tune import Session, default_document, load_document, start

    if config is None:
        session = Session(default_document(), source="the paper's servomechanism (built in)")
    else:
        try:
            doc, csv_text = load_document(config)
        except ConfigError as exc:
            raise click.BadParameter(str(exc), param_hint="CONFIG") from None
        session = Session(doc, csv_text=csv_text, source=config.name)
    try:
        server, thread = start(session, port=port)
    except OSError:
        server, thread = start(session, port=0)
        _say(f"port {port} is busy; using {server.port}")
    click.echo(f"previewctl tune: open {server.url}")
    click.echo("(Ctrl-C stops the server)")
    if not no_browser:
        import webbrowser

        webbrowser.open(server.url)
    try:
        while thread.is_alive():
            thread.join(0.5)
    finally:
        server.shutdown()
        server.server_close()
        session.close()


class _LazyCommands(MutableMapping[str, click.Command]):
    """The top-level group's commands, ``walk`` and ``sweep`` imported when first looked up.

    Their modules import the walking package and the campaign package (a tenth of a second
    together): ``previewctl sweep`` does not pay for ``walk``, nor ``design`` for either. The
    names are listed (``--help``, ``cli.commands``) without importing anything.
    """

    LAZY: ClassVar[dict[str, tuple[str, str]]] = {
        "walk": ("previewctl.walking.cli", "walk"),
        "sweep": ("previewctl.campaign.cli", "sweep"),
    }

    def __init__(self, loaded: MutableMapping[str, click.Command]) -> None:
        self._loaded = dict(loaded)

    def __getitem__(self, name: str) -> click.Command:
        if name not in self._loaded and name in self.LAZY:
            import importlib

            module, attr = self.LAZY[name]
            self._loaded[name] = getattr(importlib.import_module(module), attr)
        return self._loaded[name]

    def __setitem__(self, name: str, command: click.Command) -> None:
        self._loaded[name] = command

    def __delitem__(self, name: str) -> None:
        del self._loaded[name]

    def __iter__(self) -> Iterator[str]:
        return iter({**self._loaded, **dict.fromkeys(self.LAZY)})

    def __len__(self) -> int:
        return len(set(self._loaded) | set(self.LAZY))


cli.commands = _LazyCommands(cli.commands)


#: exit codes of an interrupted run: 128 + the signal number, as a shell reports it
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


class _Terminated(SystemExit):
    """SIGTERM, raised as an exception so that the writers' cleanup runs."""


def _on_sigterm(signum: int, frame: Any) -> None:
    raise _Terminated(EXIT_TERMINATED)


def _os_error(exc: OSError) -> str:
    """One line naming the file and the problem of an OSError."""
    if isinstance(exc, _atomic.OutputError) or not exc.filename:
        return str(exc)
    name = exc.filename if exc.filename2 is None else f"{exc.filename} -> {exc.filename2}"
    return f"{name}: {exc.strerror or exc}"


def _say(message: str) -> None:
    """A line on stderr that cannot itself fail (a closed stderr, a second Ctrl-C)."""
    with contextlib.suppress(OSError, ValueError):
        click.echo(message, err=True)


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the CLI and map errors to exit codes (module docstring).

    Ctrl-C (SIGINT) and SIGTERM end the run with one line on stderr and exit
    codes 130 and 143, after the files being written are cleaned up
    (docs/reliability.md).
    """
    saved = _handlers()
    if _main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)
    formatwarning = warnings.formatwarning
    warnings.formatwarning = _plain_warning  # one line per warning, without Python's source location
    try:
        with extension_imports_held():  # a Ctrl-C never lands inside a compiled module's import
            code = _run(argv)
    except KeyboardInterrupt:
        _ignore_sigint()
        _say("previewctl: interrupted")
        return EXIT_INTERRUPTED
    except _Terminated:
        _ignore_sigint()
        _say("previewctl: terminated")
        return EXIT_TERMINATED
    except BrokenPipeError:
        # the reader of stdout went away (previewctl ... | head): nothing more to say
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - replaces the closed pipe until exit
        return 1
    finally:
        warnings.formatwarning = formatwarning
        _restore(saved)
    if _sweep_finished() and argv is None:  # the command line of this process: the command owns it
        _end_now(code)
    return code


def _sweep_finished() -> bool:
    """Whether the command just run was a ``previewctl sweep`` that finished (its store written and
    closed, its lock released, its workers gone: ``previewctl.campaign.cli.finished``); cleared, so that
    it says so of this command only."""
    sweep = sys.modules.get("previewctl.campaign.cli")
    done = bool(getattr(sweep, "finished", False))
    if done:
        sweep.finished = False  # type: ignore[union-attr]
    return done


def _end_now(code: int) -> None:
    """End the process at once (``os._exit``) after a ``previewctl sweep`` that finished
    (:func:`_sweep_finished`), instead of the interpreter's teardown (0.1-0.2 s here: the modules,
    numba's and Arrow's objects freed one by one), once it is safe: its output flushed, no other thread
    left to wait for. Otherwise (an error code, a closed pipe, a thread still running) nothing happens
    and the interpreter ends as usual; so does a caller's own ``main(argv)``.
    """
    if code != 0:
        return
    if any(t is not threading.main_thread() and not t.daemon for t in threading.enumerate()):
        return
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):  # a closed pipe: the usual exit reports it
        return
    if "logging" in sys.modules:
        import logging

        logging.shutdown()
    os._exit(code)


def _plain_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                   line: str | None = None) -> str:
    """A warning as the command line prints it: ``previewctl: warning: <message>`` on one line."""
    text = " ".join(str(message).split())
    return f"previewctl: warning: {text}\n"


def _handlers() -> dict[int, Any]:
    if not _main_thread():
        return {}
    return {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}


def _restore(saved: dict[int, Any]) -> None:
    for signum, handler in saved.items():
        if handler is not None:
            signal.signal(signum, handler)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _ignore_sigint() -> None:
    if _main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run(argv: list[str] | None) -> int:
    try:
        # without standalone mode click returns (not raises) the code of a click.exceptions.Exit
        code = cli.main(args=argv, prog_name="previewctl", standalone_mode=False)
    except click.exceptions.Exit as exc:
        return int(exc.exit_code)
    except click.ClickException as exc:
        exc.show()
        return 2
    except click.exceptions.Abort as exc:
        if isinstance(exc.__cause__, KeyboardInterrupt):
            raise exc.__cause__ from None  # click turns Ctrl-C into Abort
        _say("aborted")
        return 1
    except ConfigError as exc:
        _say(f"Error: {exc}")
        return 2
    except SizeLimitError as exc:
        _say(f"Error: {exc}")
        return 2
    except DesignError as exc:
        _say(f"design failed: {exc}")
        return 1
    except SimulationError as exc:
        _say(f"simulation failed: {exc}")
        return 1
    except BrokenPipeError:
        raise
    except OSError as exc:
        _say(f"Error: {_os_error(exc)}")
        return 2
    return code if isinstance(code, int) else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
