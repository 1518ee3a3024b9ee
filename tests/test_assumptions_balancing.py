"""The Newton balancing of the assumption checks gives the verdicts of the Osborne sweeps it replaced.

The reference is the first-order Osborne iteration that ``previewctl.design.assumptions`` used
before issue 25 (``_reference_osborne`` below, kept verbatim): the same balanced point,
reached in tens to hundreds of sweeps instead of a few Newton steps. Every case is run
both ways (the module's ``_balance`` patched to the reference) and must get the same
report, word for word once the PBH margins' digits are left out; the margins themselves
agree to a factor of 4 (two balancings stopped at Osborne's tolerance, rounded to powers
of two). The cases: the test suite's hostile ones (the servo in units over 100 decades,
exact and near violations) and plants of this file (lightly damped, unstable,
non-minimum phase, MIMO, uncontrollable modes on and near the unit circle).
"""

from __future__ import annotations

import pickle
import re

import numpy as np
import pytest

import previewctl as pc
from previewctl.design import assumptions
from previewctl.design.assumptions import _Balanced, _equal_columns, _middle, _off_diagonal_squares, _scaled

_SWEEPS, _MAX_LOG2 = 500, 250.0


def _reference_osborne(W, b2, c2, size2=0.0):  # type: ignore[no-untyped-def]
    """The pre-issue-25 ``assumptions._osborne``: simultaneous Osborne sweeps, 1/8 of each log ratio."""
    n = W.shape[0]
    x, xn, g = np.zeros(n), 0.0, 0.0
    WT = W.T
    lo, hi = -_MAX_LOG2, _MAX_LOG2
    with np.errstate(divide="ignore"):
        lb, lc = np.log2(b2), np.log2(c2)
        node = bool(np.any(b2 > 0.0) and np.any(c2 > 0.0))
        log2_size = float(np.log2(2.0 * size2)) if size2 > 0.0 else 0.0
        for _ in range(_SWEEPS):
            lbn = lb + 2.0 * (xn + g - x)
            lcn = lc + 2.0 * (g - xn + x)
            col2 = _log2_rows(WT, -2.0 * x) + 2.0 * x
            row2 = _log2_rows(W, 2.0 * x) - 2.0 * x
            col2, row2 = np.logaddexp2(col2, lcn), np.logaddexp2(row2, lbn)
            live = np.isfinite(col2) & np.isfinite(row2)
            lr = np.zeros(n)
            lr[live] = row2[live] - col2[live]
            lrn = lgn = 0.0
            if node:
                sb, sc = _log2_sum(lbn), _log2_sum(lcn)
                lrn = sc - sb
                lgn = log2_size - float(np.logaddexp2(sb, sc)) if size2 > 0.0 else 0.0
            if max(float(np.abs(lr).max(initial=0.0)), abs(lrn), abs(lgn)) < 0.1:
                break
            x = np.minimum(np.maximum(x + 0.125 * lr, lo), hi)
            xn = min(max(xn + 0.125 * lrn, lo), hi)
            g = min(max(g + 0.25 * lgn, lo), hi)
    return x, xn, g


def _log2_rows(W, v):  # type: ignore[no-untyped-def]
    top = float(v.max(initial=0.0))
    return np.log2(W @ np.exp2(v - top)) + top


def _log2_sum(v):  # type: ignore[no-untyped-def]
    top = float(np.max(v, initial=-np.inf))
    if not np.isfinite(top):
        return -np.inf
    return top + float(np.log2(np.sum(np.exp2(v - top))))


def _reference_balance(A, B, C):  # type: ignore[no-untyped-def]
    """The pre-issue-25 ``assumptions._balance`` with the reference Osborne iteration."""
    n = A.shape[0]
    zero = np.zeros(n)
    x0, _, _ = _reference_osborne(_off_diagonal_squares(A, _middle(A)), zero, zero)
    d0 = np.exp2(np.round(x0))
    A0 = _scaled(A, d0)
    if not np.all(np.isfinite(A0)):
        d0, A0 = np.ones(n), A
    B0 = _equal_columns(B / d0[:, None])
    C0 = _equal_columns((C * d0[None, :]).T).T
    a0, b0, c0 = _middle(A0), _middle(B0), _middle(C0)
    size2 = float(np.sum((A0 / a0) ** 2))
    x, xn, g = _reference_osborne(
        _off_diagonal_squares(A0, a0), np.sum((B0 / b0) ** 2, axis=1), np.sum((C0 / c0) ** 2, axis=0), size2
    )
    d = np.exp2(np.round(x))
    Ab = _scaled(A0, d)
    if not np.all(np.isfinite(Ab)):
        d, Ab = np.ones(n), A0
    nu = float(np.linalg.norm(Ab)) or 1.0
    Bb = (B0 / b0) / d[:, None] * (2.0 ** (xn + g) * a0)
    Cb = (C0 / c0) * d[None, :] * (2.0 ** (g - xn) * a0)
    return _Balanced(Ab, Bb, Cb, nu)


# ----------------------------------------------------------------------------- the cases


def in_units(sys_: pc.DiscreteSystem, T: np.ndarray, Su: object = 1.0, Sy: object = 1.0) -> pc.DiscreteSystem:
    """The same plant with ``x = T x'``, ``u = Su u'``, ``y' = Sy y`` (as in test_assumptions_scaling)."""
    Ti = np.linalg.inv(T)
    return pc.DiscreteSystem(Ti @ sys_.A @ T, Ti @ sys_.B * Su, Sy * (sys_.C @ T), sys_.D * Su * Sy, dt=sys_.dt)


def hidden(A: np.ndarray, B: np.ndarray, C: np.ndarray, seed: int = 3) -> pc.DiscreteSystem:
    V, _ = np.linalg.qr(np.random.default_rng(seed).standard_normal((A.shape[0], A.shape[0])))
    return pc.DiscreteSystem(V @ A @ V.T, V @ B, C @ V.T, dt=1)


def units(n: int, decades: float, seed: int = 7) -> np.ndarray:
    return np.diag(10.0 ** np.random.default_rng(seed).uniform(-decades, decades, n))


def rotation(th: float, r: float = 1.0) -> np.ndarray:
    return r * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])


def oscillator(r: float, reached: bool, seen: bool = True) -> pc.DiscreteSystem:
    """A lightly damped (``r < 1``), undamped (1) or growing oscillator at angle 0.4 with two stable modes.

    ``reached``: ``B`` acts on it; ``seen``: it drives the third state, which ``C`` sees (else
    nothing the output sees depends on it).
    """
    A = np.zeros((4, 4))
    A[:2, :2] = rotation(0.4, r)
    A[2, 2], A[3, 3] = 0.5, -0.2
    A[2, 0] = 1.0 if seen else 0.0  # the oscillator drives the third state, or nothing
    B = np.array([[1.0 if reached else 0.0], [0.0], [1.0], [1.0]])
    C = np.array([[1.0 if seen else 0.0, 0.0, 1.0, 1.0]])
    return hidden(A, B, C)


def mimo(seed: int, m: int = 2, p: int = 2, n: int = 5) -> pc.DiscreteSystem:
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) / np.sqrt(n) * 1.1  # a few unstable modes
    return pc.DiscreteSystem(A, rng.standard_normal((n, m)), rng.standard_normal((p, n)), dt=1)


def non_minimum_phase() -> pc.DiscreteSystem:
    # G(z) = (z - 1.5) / ((z - 0.9)(z - 0.3)): a zero outside the circle, none at 1
    A = np.array([[1.2, -0.27], [1.0, 0.0]])
    return pc.DiscreteSystem(A, [[1.0], [0.0]], [[1.0, -1.5]], dt=1)


def mimo_zero_at_one() -> pc.DiscreteSystem:
    # two decoupled channels, 1 / (z - 0.7) and (z - 1) / ((z - 0.5)(z - 0.2)): a transmission zero at 1
    A = np.zeros((3, 3))
    A[0, 0] = 0.7
    A[1:, 1:] = [[0.7, -0.1], [1.0, 0.0]]
    B = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -1.0]])
    return hidden(A, B, C)


def mimo_uncontrollable_on_circle() -> pc.DiscreteSystem:
    A = np.zeros((5, 5))
    A[:2, :2] = rotation(0.9)
    A[2:, 2:] = np.diag([0.4, -0.3, 0.6])
    A[3, 0] = 0.8
    B = np.zeros((5, 2))
    B[2:, :] = np.random.default_rng(4).standard_normal((3, 2))
    return hidden(A, B, np.random.default_rng(5).standard_normal((2, 5)))


def servo_units(T: np.ndarray, Su: float = 1.0, Sy: float = 1.0) -> pc.DiscreteSystem:
    return in_units(pc.models.servomechanism(), T, Su, Sy)


CASES: dict[str, tuple[pc.DiscreteSystem, dict[str, object]]] = {
    "servo": (pc.models.servomechanism(), {"Q": 20, "R": 1}),
    "servo, states over 100 decades": (servo_units(np.diag([1e-50, 1.0, 1e50, 1.0])), {"Q": 20, "R": 1}),
    "servo, states over 24 decades, input 1e-6, output 1e6": (
        servo_units(np.diag([1e-12, 1e-4, 1e4, 1e12]), 1e-6, 1e6), {"Q": 20, "R": 1}),
    "servo x 1e-8": (servo_units(1e-8 * np.eye(4)), {"Q": 20, "R": 1}),
    "servo, input x 1e8": (servo_units(np.eye(4), 1e8), {"Q": 20, "R": 1}),
    "helicopter, each channel in its units": (
        in_units(pc.models.helicopter(), units(pc.models.helicopter().n, 6, seed=1),
                 np.array([1e-4, 1e3]), np.array([[1e5], [1e-2]])), {"Q": 1, "R": 1}),
    "lightly damped, reached (r = 0.9995)": (in_units(oscillator(0.9995, True), units(4, 6)), {}),
    "lightly damped, not reached (r = 0.9995, inside the band)": (in_units(oscillator(0.9995, False), units(4, 6)), {}),
    "undamped, not reached": (in_units(oscillator(1.0, False), units(4, 8)), {}),
    "growing by 1e-6, not reached": (in_units(oscillator(1.0 + 1e-6, False), units(4, 8)), {}),
    "decaying by 1e-6, not reached": (in_units(oscillator(1.0 - 1e-6, False), units(4, 8)), {}),
    "unstable (r = 1.3), not reached": (in_units(oscillator(1.3, False), units(4, 3)), {}),
    "unstable (r = 1.3), reached": (in_units(oscillator(1.3, True), units(4, 3)), {}),
    "undamped, reached, not seen": (in_units(oscillator(1.0, True, seen=False), units(4, 5)), {}),
    "lightly damped (0.9999), reached, not seen": (in_units(oscillator(0.9999, True, seen=False), units(4, 5)), {}),
    "non-minimum phase": (in_units(non_minimum_phase(), np.diag([1e-4, 1e4])), {}),
    "MIMO 2 x 2, random units": (in_units(mimo(0), units(5, 5), np.array([1e3, 1e-2]), np.array([[1e-3], [1e4]])), {}),
    "MIMO 3 x 2": (mimo(1, m=3, p=2), {}),
    "MIMO 1 input, 2 outputs": (mimo(2, m=1, p=2), {}),
    "MIMO zero at 1": (mimo_zero_at_one(), {}),
    "MIMO uncontrollable on the circle": (in_units(mimo_uncontrollable_on_circle(), units(5, 4)), {}),
    "decoupled b = 1e-12": (pc.DiscreteSystem(np.diag([1.2, 0.5]), [[1e-12], [1.0]], [[1.0, 1.0]], dt=1), {}),
    "decoupled b = 1e-24": (pc.DiscreteSystem(np.diag([1.2, 0.5]), [[1e-24], [1.0]], [[1.0, 1.0]], dt=1), {}),
    "double integrator": (pc.DiscreteSystem([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], [[1.0, 0.0]], dt=1), {}),
    "integrator chain of 3 (reducible A)": (
        pc.DiscreteSystem(np.eye(3) + np.eye(3, k=1), [[0.0], [0.0], [1.0]], [[1.0, 0.0, 0.0]], dt=1), {}),
}

_MARGIN = re.compile(r"PBH margin ([0-9.e+-]+)")


def _copy(s: pc.DiscreteSystem) -> pc.DiscreteSystem:
    """A fresh object (its own, empty store of derived values)."""
    return pc.DiscreteSystem(s.A, s.B, s.C, s.D, s.E, dt=s.dt)


def _reports(s: pc.DiscreteSystem, kw: dict[str, object], form: str, monkeypatch: pytest.MonkeyPatch) -> tuple[str, str]:
    new = str(pc.check_assumptions(_copy(s), form=form, **kw))  # type: ignore[arg-type]
    with monkeypatch.context() as mp:
        mp.setattr(assumptions, "_balance", _reference_balance)
        ref = str(pc.check_assumptions(_copy(s), form=form, **kw))  # type: ignore[arg-type]
    return new, ref


@pytest.mark.parametrize("form", ["integral", "plain"])
@pytest.mark.parametrize("case", list(CASES), ids=list(CASES))
def test_same_report_as_the_osborne_sweeps(case: str, form: str, monkeypatch: pytest.MonkeyPatch) -> None:
    s, kw = CASES[case]
    new, ref = _reports(s, kw, form, monkeypatch)
    assert _MARGIN.sub("PBH margin _", new) == _MARGIN.sub("PBH margin _", ref)
    for a, b in zip(_MARGIN.findall(new), _MARGIN.findall(ref), strict=True):
        x, y = float(a), float(b)
        assert (x == 0.0 and y < 1e-15) or (y == 0.0 and x < 1e-15) or 0.25 <= x / y <= 4.0


def test_the_cases_hold_both_verdicts() -> None:
    # the file is a test of the verdicts only if both kinds occur in each form
    for form in ("integral", "plain"):
        oks = {pc.check_assumptions(_copy(s), form=form, **kw).ok for s, kw in CASES.values()}  # type: ignore[arg-type]
        assert oks == {True, False}


@pytest.mark.parametrize("seed", range(6))
def test_margins_at_every_eigenvalue_agree_with_the_osborne_sweeps(seed: int) -> None:
    # the H1 margins of random plants in random units, at every eigenvalue (not only the tested
    # ones): the two balancings give the same numbers to a factor of 4
    rng = np.random.default_rng(seed)
    n, m, p = 4 + seed, 1 + seed % 2, 1 + seed % 3
    s = pc.DiscreteSystem(rng.standard_normal((n, n)) / np.sqrt(n), rng.standard_normal((n, m)),
                          rng.standard_normal((p, n)), dt=1)
    s = in_units(s, units(n, 4, seed=seed))
    eigs = np.linalg.eigvals(s.A).astype(complex)
    out = []
    for bal in (assumptions._balance(s.A, s.B, s.C), _reference_balance(s.A, s.B, s.C)):
        out.append(assumptions._pbh_margins(bal.A.T, bal.B.T, bal.nu, eigs))
    ratio = out[0] / out[1]
    assert np.all((ratio > 0.25) & (ratio < 4.0)), ratio


# ----------------------------------------------------------------------------- the store


def test_checks_are_kept_on_the_system_and_not_pickled() -> None:
    servo = _copy(pc.models.servomechanism())
    first = pc.check_assumptions(servo, Q=20, R=1, horizon=3)
    assert "_derived_values" in servo.__dict__
    # a second problem of the same system (another horizon) reuses the stored checks
    again = pc.check_assumptions(servo, Q=20, R=1, horizon=9)
    assert again.checks[:3] == first.checks[:3] and again.checks[3].detail.endswith("h = 9 >= 0")
    # other weights of a MIMO plant: another H2 entry, the same plant entries
    heli = _copy(pc.models.helicopter())
    a = pc.check_assumptions(heli, Q=np.diag([1.0, 0.0]), R=1)
    b = pc.check_assumptions(heli, Q=1, R=1)
    assert not a.ok and a.failed[0].name == "H2" and b.ok
    # not part of the value: pickling drops the store, equality stays by identity
    copy = pickle.loads(pickle.dumps(servo))
    assert "_derived_values" not in copy.__dict__ and copy != servo and servo == servo
    assert str(pc.check_assumptions(copy, Q=20, R=1, horizon=3)) == str(first)


def test_store_keeps_at_most_its_size() -> None:
    from previewctl.system import DERIVED_MAX

    s = _copy(pc.models.servomechanism())
    for q in range(1, 3 * DERIVED_MAX):
        pc.check_assumptions(s, Q=float(q), R=1)
    assert len(s.__dict__["_derived_values"]) <= DERIVED_MAX
