"""Size guards: a call that would need more memory than the limit is refused before it allocates.

The fault class of issue 11 item 5 (docs/reliability.md). The estimates of previewctl._limits
are checked against the measured peak (tracemalloc) of real runs, so that a guard that no longer
matches the code fails here; the refusals are checked to come before the allocation (a tiny peak).
"""

from __future__ import annotations

import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import previewctl as pc
from previewctl import _limits, walking
from previewctl.cli import main
from previewctl.errors import SizeLimitError

SERVO = pc.models.servomechanism()
LQ = pc.design_preview(SERVO, Q=20, R=1, horizon=7)


def peak_of(call: Callable[[], Any]) -> tuple[Any, int]:
    """The result (or the exception) of ``call`` and the peak of the memory it allocated."""
    tracemalloc.start()
    try:
        out: Any = call()
    except Exception as exc:  # the refusal is the result here
        out = exc
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return out, peak


# -- the limit ---------------------------------------------------------------------------------
@pytest.mark.parametrize(("text", "expected"), [
    ("2147483648", 2147483648.0), ("500MB", 500e6), ("8GiB", 8 * 2.0**30), ("1.5 TB", 1.5e12),
    ("64kib", 65536.0), ("none", None), ("OFF", None), ("", float(_limits.DEFAULT_LIMIT)),
])
def test_the_limit_is_read_from_the_environment(text: str, expected: float | None,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    # the expected values are the units' definitions (SI kB/MB/GB/TB, IEC KiB/MiB/GiB/TiB)
    monkeypatch.setenv(_limits.ENV, text)
    assert _limits.memory_limit() == expected


def test_the_default_limit_is_2_gib(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(_limits.ENV, raising=False)
    assert _limits.memory_limit() == 2 * 1024**3


@pytest.mark.parametrize("text", ["lots", "12 parsecs", "-5GB", "0"])
def test_a_bad_limit_is_a_clear_error(text: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(_limits.ENV, text)
    with pytest.raises(SizeLimitError, match=_limits.ENV):
        _limits.memory_limit()


def test_sizes_are_shown_in_binary_units() -> None:
    # 36.4 TiB = 36.4 * 2**40 bytes: the duration = 1e12 request
    assert _limits.format_bytes(36.4 * 2**40) == "36.4 TiB"
    assert _limits.format_bytes(512) == "512 B" and _limits.format_bytes(3 * 2**30) == "3 GiB"


# -- simulate ----------------------------------------------------------------------------------
def test_a_run_past_the_limit_is_refused_before_it_allocates() -> None:
    out, peak = peak_of(lambda: pc.simulate(SERVO, LQ, np.ones(10), steps=10**8))
    assert isinstance(out, SizeLimitError) and isinstance(out, MemoryError)
    msg = str(out)
    assert "simulate: 100000000 samples" in msg and "GiB" in msg and "shorter run" in msg
    assert _limits.ENV in msg
    assert peak < 1e6  # nothing of the run's size was allocated


def test_the_user_can_raise_or_lower_the_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(_limits.ENV, "1MB")
    with pytest.raises(SizeLimitError, match=r"over the limit of 977 KiB"):
        pc.simulate(SERVO, LQ, np.ones(20_000))
    monkeypatch.setenv(_limits.ENV, "none")
    assert pc.simulate(SERVO, LQ, np.ones(20_000)).steps == 20_000


@pytest.mark.parametrize("kind", ["lq", "apc", "mrac"])
def test_the_run_estimate_bounds_the_measured_peak(kind: str) -> None:
    ctrl = {"lq": LQ,
            "apc": pc.design_apc(SERVO, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.01),
            "mrac": pc.design_mrac(SERVO, Q=20, R=1, Gamma=0.01)}[kind]
    N = 50_000
    r = np.ones(N)
    # the compiled adaptive loop when numba is there (kernel="numba"), compiled outside the measurement:
    # the first compiled run of a process would otherwise count numba's import and cache load
    from previewctl.adaptive.kernels import tiering

    route = "numba" if tiering.compile_now(self_tuning=False) and kind != "lq" else "auto"
    res, peak = peak_of(lambda: pc.simulate(SERVO, ctrl, r, kernel=route))
    assert res.steps == N
    est = _limits.run_bytes(N, n=4, m=1, p=1, horizon=7, extra=getattr(ctrl, "regressor_size", 0))
    # the estimate is an upper bound of the real run, and not a wild one
    assert 0.4 * est < peak < est, (peak, est)


def test_a_batch_past_the_limit_is_refused_before_it_allocates() -> None:
    out, peak = peak_of(lambda: pc.simulate_batch([SERVO] * 1000, LQ, np.ones(10), steps=10**6))
    assert isinstance(out, SizeLimitError)
    # 1000 members x 2 x 8 B x (1e6 + 7) samples x (4n + 3m + 7p + 2 = 28) floats = 4.48e11 B = 417 GiB
    assert "simulate_batch: 1000 x 1000000 samples needs about 417 GiB" in str(out)
    assert peak < 5e6


def test_the_batch_estimate_bounds_the_measured_peak() -> None:
    N, size = 20_000, 8
    r = np.ones(N)
    pc.simulate_batch([SERVO] * size, LQ, r[:500])
    res, peak = peak_of(lambda: pc.simulate_batch([SERVO] * size, LQ, r))
    assert res.y.shape == (size, N, 1)
    # size runs' worth: an upper bound (the batch shares the reference and the padding)
    est = size * _limits.run_bytes(N, n=4, m=1, p=1, horizon=7)
    assert 0.1 * est < peak < est, (peak, est)


# -- the config and the CLI --------------------------------------------------------------------
BIG = """[system]
model = "servo"
[design]
Q = 20
R = 1
horizon = 7
[reference]
kind = "step"
value = 1
[simulation]
duration = 1e12
"""


def test_the_cli_refuses_a_huge_duration_with_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "big.toml"
    cfg.write_text(BIG)
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "simulation.duration = 1e+12 s at dt = 0.2 s: 5000000000001 samples" in err
    assert "PiB" in err and _limits.ENV in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_a_long_cli_run_says_that_it_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    import previewctl.cli as cli

    monkeypatch.setattr(cli, "LONG_RUN", 100)
    cfg = tmp_path / "run.toml"
    cfg.write_text(BIG.replace("duration = 1e12", "steps = 150"))
    assert main(["simulate", str(cfg), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert "simulating 150 samples ..." in err and "simulated 150 samples in" in err


# -- designs -----------------------------------------------------------------------------------
def test_the_augmented_method_at_a_huge_horizon_is_refused_before_it_allocates() -> None:
    out, peak = peak_of(lambda: pc.design_preview(SERVO, Q=20, R=1, horizon=100_000, method="augmented"))
    assert isinstance(out, SizeLimitError)
    assert "method='augmented', horizon=100000" in str(out) and "method='structured'" in str(out)
    assert peak < 50e6  # the problem's data, not the 100005 x 100005 matrices


@pytest.mark.parametrize("gamma", [None, 27.36])
def test_the_augmented_estimate_bounds_the_measured_peak(gamma: float | None) -> None:
    h = 150
    _, peak = peak_of(lambda: pc.design_preview(SERVO, Q=20, R=1, horizon=h, gamma=gamma, method="augmented"))
    est = _limits.augmented_design_bytes(5 + (h + 1))  # N = N0 + (h + 1) q, N0 = n + p = 5, q = 1
    assert 0.5 * est < peak < est, (peak, est)


def test_the_structured_estimate_bounds_the_measured_peak() -> None:
    h = 4000
    _, peak = peak_of(lambda: pc.design_preview(SERVO, Q=20, R=1, horizon=h, gamma=27.36))
    est = _limits.structured_design_bytes(h, N0=5, q=1, m=1)
    # an upper bound; tight (0.9) when every level runs, looser since the H-infinity recursion stops
    # at its proven convergence level (design.convergence: about 150 levels on the servo, 0.35 here)
    assert 0.2 * est < peak < est, (peak, est)


def test_a_structured_design_past_a_lowered_limit_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(_limits.ENV, "100kB")
    with pytest.raises(SizeLimitError, match=r"design_preview\(horizon=5000\).*shorter preview horizon"):
        pc.design_preview(SERVO, Q=20, R=1, horizon=5000, gamma=27.36)


# -- walks -------------------------------------------------------------------------------------
def test_a_huge_walk_is_refused_before_it_allocates() -> None:
    # six single supports of 1e4 s, seven double ones of 0.2 s, 1 s + 1.5 s standing: 60003.9 s,
    # at 5 ms 12000781 samples (and the plan is cheap to build)
    plan = walking.straight_walk(n_steps=6, timing=walking.StepTiming(single=1e4))
    out, peak = peak_of(lambda: walking.generate_walk(plan, zc=0.814))
    assert isinstance(out, SizeLimitError)
    assert "generate_walk: 12000781 samples" in str(out) and "fewer steps" in str(out)
    assert peak < 50e6


def test_a_walk_config_of_100000_steps_is_refused_before_its_plan_is_built(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "long.toml"
    cfg.write_text("[walk]\nn_steps = 100000\n")
    # the default timing: 1 + 1.5 + 0.2 + 100000 (0.8 + 0.2) s = 100002.7 s, at 5 ms 20000541 samples
    assert main(["walk", str(cfg), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "walk.n_steps = 100000 with timing initial = 1, single = 0.8, double = 0.2, final = 1.5 s: " \
        "about 20000541 samples" in err and "GiB" in err
    assert not (tmp_path / "out").exists()


def test_the_walk_estimate_bounds_the_measured_peak() -> None:
    plan = walking.straight_walk(n_steps=30)
    walking.generate_walk(walking.straight_walk(n_steps=2), zc=0.814)  # the imports, not measured
    res, peak = peak_of(lambda: walking.generate_walk(plan, zc=0.814))
    est = _limits.walk_bytes(len(res.t))
    # an upper bound, within a factor 2.5 (the closed loop through the kernel layer keeps less than
    # the earlier Schur + lfilter one: about 360 bytes a sample)
    assert 0.4 * est < peak < 1.2 * est, (peak, est)
