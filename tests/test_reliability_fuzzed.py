"""Faults found by a hostile-input sweep of the CLI's example configs (each leaf key set to a hostile
value: signs, 0, +-1e308, 1e-320, NaN, inf, strings, lists, 2**63), each now a clear error or a
correct result. The classes of docs/reliability.md: overflow, size, obscure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import previewctl as pc
from previewctl.config.signals import steps_of
from previewctl.design.augmentation import WEIGHT_RATIO_MAX
from previewctl.errors import ConfigError, DesignError, SizeLimitError

SERVO = pc.models.servomechanism()


@pytest.mark.parametrize(("kw", "name"), [({"Q": 1e308}, "Q"), ({"Q": 1.0, "Qx": [0, 0, 0, 1e308]}, "Qx"),
                                          ({"Q": 1.0, "R": 1e-301}, "Q")])
def test_overflow_weights_past_the_ratio_limit_are_refused_by_name(kw: dict, name: str) -> None:
    kw = {"R": 1.0} | kw
    with pytest.raises(DesignError, match=rf"largest entry of {name} .* more than 1e\+100 times R's"):
        pc.design_preview(SERVO, horizon=5, **kw)


def test_overflow_a_common_factor_is_not_a_ratio() -> None:
    # Q and R both near the float limit: their ratio is 20, the design is the unit-scale one
    # (the reference: the same design at Q = 20, R = 1; a common factor leaves the gains unchanged)
    big = pc.design_preview(SERVO, Q=2e300, R=1e299, horizon=5)
    unit = pc.design_preview(SERVO, Q=20, R=1, horizon=5)
    np.testing.assert_allclose(big.K_core, unit.K_core, rtol=1e-9)
    np.testing.assert_allclose(big.K_slots, unit.K_slots, rtol=1e-9)
    assert WEIGHT_RATIO_MAX == 1e100


def test_overflow_a_weight_matrix_near_the_float_limit_is_symmetrized_without_overflow() -> None:
    from previewctl._validation import weight_matrix

    with np.errstate(over="raise"):
        W = weight_matrix("Q", [[1.5e308, 0.0], [0.0, 1.0]], 2, definite=False)
    assert W[0, 0] == 1.5e308


def test_overflow_a_design_failing_past_double_precision_says_so() -> None:
    # the servo's LQ design at Q/R = 1e30 fails in the arithmetic: the message says the weights are
    # too far apart for double precision, not only that the Riccati equation has no solution
    with pytest.raises(DesignError, match=r"past the 1e\+15 \(or its inverse\) that double precision resolves"):
        pc.design_preview(SERVO, Q=1e30, R=1, horizon=5)


def test_size_a_huge_duration_is_a_size_error_not_an_overflow() -> None:
    with pytest.raises(SizeLimitError, match=r"simulation\.duration = 1e\+308 s"):
        steps_of({"duration": 1e308}, 0.5, None)


@pytest.mark.parametrize("duration", [1e-300, 0.05])
def test_obscure_a_duration_shorter_than_one_sample_is_refused(duration: float) -> None:
    with pytest.raises(ConfigError, match=r"simulation.duration: .* a run needs at least 2"):
        steps_of({"duration": duration}, 0.1, None)


def test_overflow_a_figure_of_signals_near_the_float_limit_is_drawn(tmp_path: Path) -> None:
    # a disturbance of -1e308 drove the outputs to 1e306: matplotlib's tick arithmetic overflowed
    # (OverflowError) on the axis span; the axis is clamped to +-1e306 and the figure written
    from previewctl import plots

    plant = pc.DiscreteSystem(A=[[0.9]], B=[[1.0]], C=[[1.0]], dt=0.1)
    ctrl = pc.design_preview(plant, Q=1, R=1, horizon=3)
    res = pc.simulate(plant, ctrl, np.zeros(20), x0=[1e307], start="positional")
    assert np.isfinite(res.y).all() and np.abs(res.y).max() > 1e306
    out = tmp_path / "huge.png"
    plots.plot_response(res, path=out)
    assert out.stat().st_size > 0


def test_overflow_a_subnormal_sampling_time_is_refused() -> None:
    # 1e-320 is a subnormal double: 1 / dt overflows (a walk's preview / dt was an OverflowError)
    from previewctl.errors import ShapeError

    with pytest.raises(ShapeError, match=r"dt must be at least 2\.225e-308 s"):
        pc.DiscreteSystem(A=[[0.9]], B=[[1.0]], C=[[1.0]], dt=1e-320)
    assert pc.DiscreteSystem(A=[[0.9]], B=[[1.0]], C=[[1.0]], dt=3e-308).dt == 3e-308


@pytest.mark.parametrize(("table", "key"), [("robot", "zc"), ("controller", "dt")])
def test_overflow_a_subnormal_walking_parameter_is_refused_by_name(table: str, key: str) -> None:
    from previewctl.walking.config import parse_config

    with pytest.raises(ValueError, match=rf"{key} must be at least 2\.225e-308"):
        parse_config({table: {key: 1e-320}, "walk": {"n_steps": 4}})


def test_overflow_a_subnormal_positive_config_number_is_refused() -> None:
    from previewctl._checks import number

    with pytest.raises(ConfigError, match=r"simulation\.duration: expected a positive number of at least"):
        number("simulation.duration", 5e-324, positive=True)
    assert number("simulation.duration", 1e-300, positive=True) == 1e-300


def test_overflow_a_minimal_gamma_failing_past_double_precision_says_so() -> None:
    # R = 1e308 against Q = 20: Q is 2e-307 of R, below what double precision resolves
    with pytest.raises(DesignError, match=r"no gamma up to .* the weights are 2e-307 apart"):
        pc.minimal_gamma(SERVO, Q=20, R=1e308, horizon=5)


def test_size_a_walk_of_a_huge_step_time_names_the_timing(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    # a single support of 1e12 s: the size error names the timing, not only the step count
    from previewctl.cli import main

    cfg = tmp_path / "long.toml"
    cfg.write_text("[timing]\nsingle = 1e12\n[walk]\nn_steps = 8\n", encoding="utf-8")
    assert main(["walk", str(cfg), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "walk.n_steps = 8 with timing initial = 1, single = 1e+12," in err and "PiB" in err
    assert not (tmp_path / "out").exists()


def test_obscure_a_ctrl_c_that_an_import_turns_into_an_import_error_exits_130(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    # seen on a fresh clone: SIGINT while numpy imported its C parts surfaced as numpy's ImportError
    # ("Importing the numpy C-extensions failed"), a traceback instead of exit 130. A finder that does
    # what numpy does: a signal that lands inside the import makes it raise ImportError
    import importlib.abc
    import importlib.machinery
    import importlib.util
    import os
    import signal
    import sys
    import types

    import _previewctl_entry
    import previewctl.cli

    before = signal.getsignal(signal.SIGINT)
    loaded = previewctl.cli

    class Loaded(importlib.abc.Loader):
        # the module already imported, handed back as it is: the test never runs its code a second
        # time (a second module object would leave the tests after this one patching the wrong one)
        def create_module(self, spec: object) -> types.ModuleType:
            return loaded

        def exec_module(self, module: object) -> None:
            pass

    class Interrupted(importlib.abc.MetaPathFinder):
        def __init__(self, signals: int) -> None:
            self.signals = signals

        def find_spec(self, name: str, path: object, target: object = None) -> importlib.machinery.ModuleSpec | None:
            if name != "previewctl.cli":
                return None
            try:
                for _ in range(self.signals):
                    os.kill(os.getpid(), signal.SIGINT)
            except KeyboardInterrupt as exc:
                raise ImportError("the C-extensions failed") from exc
            return importlib.util.spec_from_loader(name, Loaded())

    def entry_with(finder: importlib.abc.MetaPathFinder) -> int:
        with monkeypatch.context() as m:
            m.delitem(sys.modules, "previewctl.cli", raising=False)
            m.setattr(sys, "meta_path", [finder, *sys.meta_path])
            return _previewctl_entry.main()

    # one Ctrl-C: held until the import ends, then the run ends (the command itself never starts)
    assert entry_with(Interrupted(1)) == 130
    assert capsys.readouterr().err == "previewctl: interrupted\n"
    # a second Ctrl-C acts at once: the import fails, and the failure is the interruption it is
    assert entry_with(Interrupted(2)) == 130
    assert capsys.readouterr().err == "previewctl: interrupted\n"

    # a real ImportError (no signal) is not an interruption
    class Broken(importlib.abc.MetaPathFinder):
        def find_spec(self, name: str, path: object, target: object = None) -> None:
            if name == "previewctl.cli":
                raise ImportError("broken")
            return None

    with pytest.raises(ImportError, match="broken"):
        entry_with(Broken())
    assert signal.getsignal(signal.SIGINT) is before
    assert sys.modules["previewctl.cli"] is loaded and previewctl.cli is loaded
