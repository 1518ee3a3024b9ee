"""Hang: a design of a plant far larger than meant (issue 24: ``n = 2000`` ran past 90 s).

A dense Riccati solve of order ``N`` costs ``N^3`` (about 7 s of one core at 400, about 15
minutes at 2000, with nothing to show meanwhile) and the assumption checks before it cost as
much. ``previewctl._limits.check_order`` refuses an order past ``PREVIEWCTL_ORDER_LIMIT``
(default 1000) with a ``SizeLimitError`` that gives the order, the limit, the estimated time and
the way to raise the limit, before any check runs (the tests make the checks fail if reached).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import previewctl as pc
from previewctl import _limits
from previewctl.cli import main
from previewctl.design import preview as preview_module
from previewctl.errors import SizeLimitError
from previewctl.estimator import kalman as kalman_module

N = 2000


def _big(n: int = N) -> pc.DiscreteSystem:
    """A stable chain of ``n`` first-order lags (controllable and observable)."""
    A = 0.5 * np.eye(n) + np.diag(np.full(n - 1, 0.1), -1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    C = np.zeros((1, n))
    C[0, -1] = 1.0
    return pc.DiscreteSystem(A, B, C, dt=0.1)


@pytest.fixture
def no_checks(monkeypatch: pytest.MonkeyPatch) -> None:
    """The n^3 checks and solves fail the test if a refused call reaches them."""
    def reached(*args: object, **kwargs: object) -> None:
        raise AssertionError("the guard let the call reach its O(n^3) work")

    monkeypatch.setattr(preview_module, "assumptions_of", reached)
    monkeypatch.setattr(kalman_module, "require_detectable", reached)
    monkeypatch.setattr("scipy.linalg.solve_discrete_are", reached)


@pytest.mark.usefixtures("no_checks")
@pytest.mark.parametrize(("call", "what", "order"), [
    (lambda s: pc.design_preview(s, Q=1, R=1, horizon=5), r"design_preview: .* \(2000 states \+ 1 output, "
                                                          r"integral form\)", 2001),
    (lambda s: pc.design_preview(s, Q=1, R=1, horizon=5, gamma=10.0, form="plain"),
     r"design_preview: .* \(2000 states\)", 2000),
    (lambda s: pc.minimal_gamma(s, Q=1, R=1, horizon=5), r"minimal_gamma: ", 2001),
    (lambda s: pc.design_apc(s, Q=1, R=1, horizon=5, Gamma=0.1), r"design_preview: ", 2001),
    (lambda s: pc.design_mrac(s, Q=1, R=1, Gamma=0.1), r"a Riccati equation", 2000),
    (lambda s: pc.design_kalman(s, W=1, V=1), r"design_kalman: the filtering Riccati equation", 2000),
])
def test_hang_a_2000_state_design_is_refused_before_it_computes(call, what: str, order: int) -> None:
    with pytest.raises(SizeLimitError) as info:
        call(_big())
    msg = str(info.value)
    assert pc.errors.SizeLimitError is type(info.value)
    assert isinstance(info.value, ValueError)
    import re

    assert re.search(what, msg), msg
    assert f"order {order} is over the limit of 1000" in msg
    assert "about 15 minutes of one core" in msg  # 7 s x (2000 / 400)^3 = 875 s
    assert f"{_limits.ORDER_ENV}={order}, or 'none'" in msg and "balred" in msg


def test_hang_the_augmented_route_is_refused_past_the_order_limit() -> None:
    # the servo at h = 1500: augmented order N0 + L q = 5 + 1500 (the structured route has order 5)
    with pytest.raises(SizeLimitError, match=r"method='augmented', horizon=1500\): the augmented Riccati "
                                             r"equation: order 1505 .*use method='structured'"):
        pc.design_preview(pc.models.servomechanism(), Q=20, R=1, horizon=1500, method="augmented")


def test_the_user_can_raise_or_lower_the_order_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    servo = pc.models.servomechanism()  # integral form: order n + p = 5
    monkeypatch.setenv(_limits.ORDER_ENV, "4")
    with pytest.raises(SizeLimitError, match=r"order 5 is over the limit of 4 .*PREVIEWCTL_ORDER_LIMIT=5"):
        pc.design_preview(servo, Q=20, R=1, horizon=7)
    monkeypatch.setenv(_limits.ORDER_ENV, "5")
    five = pc.design_preview(servo, Q=20, R=1, horizon=7)
    monkeypatch.setenv(_limits.ORDER_ENV, "none")
    assert _limits.order_limit() is None
    # the limit changes only whether the design runs, not what it gives
    np.testing.assert_array_equal(pc.design_preview(servo, Q=20, R=1, horizon=7).K_core, five.K_core)
    monkeypatch.delenv(_limits.ORDER_ENV)
    assert _limits.order_limit() == _limits.DEFAULT_ORDER_LIMIT == 1000


@pytest.mark.parametrize("text", ["many", "-3", "0", "1.5"])
def test_a_bad_order_limit_is_a_clear_error(text: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(_limits.ORDER_ENV, text)
    with pytest.raises(SizeLimitError, match=rf"{_limits.ORDER_ENV} = '{text}' is not an order: give a "
                                             r"positive integer \(2000\) or 'none'"):
        pc.design_preview(pc.models.servomechanism(), Q=20, R=1, horizon=7)


def test_the_cli_refuses_a_design_past_the_order_limit_with_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = tmp_path / "servo.toml"
    cfg.write_text('[system]\nmodel = "servo"\n[design]\nQ = 20\nR = 1\nhorizon = 7\n')
    monkeypatch.setenv(_limits.ORDER_ENV, "4")
    assert main(["design", str(cfg), "--json-out", str(tmp_path / "d.json")]) == 2
    err = capsys.readouterr().err
    assert "order 5 is over the limit of 4" in err and "Traceback" not in err
    assert not (tmp_path / "d.json").exists()
