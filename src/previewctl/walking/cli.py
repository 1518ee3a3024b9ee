"""``previewctl walk [CONFIG] [--out DIR]``: generate a walk from the shell.

Writes ``DIR/walk.csv`` (columns ``t, zmp_ref_x, zmp_ref_y, zmp_x, zmp_y,
com_x, com_y``, then the CoM velocity ``com_vx, com_vy``, acceleration
``com_ax, com_ay`` and the jerk input ``jerk_x, jerk_y``; s, m, m/s, m/s^2,
m/s^3; ``DIR`` is ``results/walk`` by default) and the figures ``DIR/walk_time.png`` and
``DIR/walk_top.png``. Without ``CONFIG`` it walks the default plan: six steps
of 0.3 m with Kajita et al. (2003)'s robot and controller. A bad
configuration is a usage error (exit code 2, the message names the key); a
design that does not exist raises :class:`~previewctl.DesignError`, which
the main entry point reports with exit code 1.
"""

from __future__ import annotations

import time
from pathlib import Path

import click
import numpy as np

from .._atomic import atomic_path, check_outputs, staged_files
from .config import ConfigError, WalkConfig, load_config
from .generator import WalkResult
from .plot import save_figures

__all__ = ["CSV_COLUMNS", "walk", "write_csv"]

CSV_COLUMNS: tuple[str, ...] = ("t", "zmp_ref_x", "zmp_ref_y", "zmp_x", "zmp_y", "com_x", "com_y",
                                 "com_vx", "com_vy", "com_ax", "com_ay", "jerk_x", "jerk_y")


def write_csv(result: WalkResult, path: str | Path) -> Path:
    """Write the trajectories of ``result`` as CSV with the columns :data:`CSV_COLUMNS`."""
    p = Path(path)
    table = np.column_stack([result.t, result.zmp_ref, result.zmp, result.com, result.com_vel,
                             result.com_acc, result.jerk])
    with atomic_path(p) as tmp:  # a temporary name renamed when complete
        np.savetxt(tmp, table, delimiter=",", header=",".join(CSV_COLUMNS), comments="", fmt="%.12g")
    return p


@click.command("walk")
@click.argument("config", required=False, type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("results/walk"), show_default=True,
              help="Directory for walk.csv and the figures (created if needed).")
def walk(config: Path | None, out_dir: Path) -> None:
    """Generate a walk by ZMP preview control and write walk.csv and the figures.

    CONFIG is a TOML file with the tables [robot], [controller], [timing] and
    [walk] or [[footsteps]] (see examples/walk.toml); without it, a six-step
    straight walk with the defaults of Kajita et al. 2003 (zc = 0.814 m,
    5 ms, 1.6 s of preview, Q = 1, R = 1e-6).
    """
    if config is not None:
        check_outputs([out_dir / name for name in ("walk.csv", "walk_time.png", "walk_top.png")], [config])
    try:
        cfg = WalkConfig() if config is None else load_config(config)
    except ConfigError as exc:
        raise click.BadParameter(str(exc), param_hint="CONFIG") from None
    t0 = time.perf_counter()
    result = cfg.generate()  # a DesignError propagates: exit code 1
    elapsed = time.perf_counter() - t0
    with staged_files(out_dir) as stage:  # the three files appear together (docs/reliability.md)
        staged = [write_csv(result, stage / "walk.csv"), *save_figures(result, stage)]
    csv, *figures = (out_dir / p.name for p in staged)
    click.echo(repr(result))
    click.echo(f"designed and generated in {elapsed * 1e3:.1f} ms")
    for p in (csv, *figures):
        click.echo(f"wrote {p}")
