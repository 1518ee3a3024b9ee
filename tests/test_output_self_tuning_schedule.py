"""The cost of the self-tuning controller from outputs: the output-error models' refit schedule.

``previewctl.adaptive.output_tuning.OE_SCHEDULE`` (docs/adaptive.md, section 6): the open-loop
output-error model ((I12), and (I20) with several channels) is fitted again once the run has
``OE_SCHEDULE`` times the samples of its last fit that described the data; at every check instead while
there is none, while it is an early one (fewer than 20 samples per coefficient), and when the loop in
force is not stable on it; the checks between hold it (code 6). Also the state recursion of (I20) (one
product per sample) against the tensor recursion it replaced, and a fit started from the last one
against a fit started from the design model. The plants are this file's own (a 2x2 plant of order 3 with
observability indices 2 and 1, a lightly damped one-channel plant of order 2), not the study's.
"""

from __future__ import annotations

import itertools
from dataclasses import replace
from typing import Any

import control as ct
import numpy as np
import pytest
from _estimation_plants import square_references, study_filter
from scipy import signal

import previewctl as pc
from previewctl.adaptive import output_tuning
from previewctl.adaptive.io_estimation import MIN_SAMPLES_PER_PARAMETER, IndexAnchor, index_anchor
from previewctl.adaptive.output_error import _recursion, _state, oe_estimate, oe_estimate_channels
from previewctl.adaptive.output_tuning import OE_SCHEDULE, loop_radius

DT = 0.1
A3 = np.array([[0.8, 0.3, 0.0], [-0.2, 0.75, 0.1], [0.0, 0.1, 0.6]])
B3 = np.array([[0.2, 0.0], [0.1, 0.05], [0.0, 0.15]])
C3 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
PLANT = pc.DiscreteSystem(A3, B3, C3, dt=DT)
#: one channel: poles 0.95 +- 0.2 j (lightly damped), a zero at -0.5
SISO = pc.DiscreteSystem.from_control(ct.tf([0.1, 0.05], [1.0, -1.9, 0.9425], DT))
DESIGN: dict[str, Any] = {"Q": 10.0, "R": 1.0, "horizon": 10}


# -- the recursion: the second route is the tensor recursion of the first version -------------------------
@pytest.mark.parametrize(("n", "rows", "cols", "w", "N"), [(4, 2, 4, 7, 300), (3, 1, 2, 3, 1), (2, 3, 2, 5, 41)])
def test_the_recursion_is_the_tensor_recursion_it_replaced(n: int, rows: int, cols: int, w: int,
                                                           N: int) -> None:
    rng = np.random.default_rng(n + N)
    A = rng.standard_normal((n, n))
    A *= 1.01 / max(abs(np.linalg.eigvals(A)))  # slightly unstable: the route the modal form leaves to it
    out, into, sig = rng.standard_normal((rows, n)), rng.standard_normal((n, cols)), rng.standard_normal((N, w))
    want = np.zeros((N, rows, cols, w))
    Z = np.zeros((n, cols, w))
    for k in range(N):  # Z(k+1) = A Z(k) + into (x) sig(k), R[k] = out Z(k)
        want[k] = np.einsum("ab,brs->ars", out, Z)
        Z = np.einsum("ab,brs->ars", A, Z) + np.einsum("ar,s->ars", into, sig[k])
    got = _recursion(A, out, into, sig)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * max(np.abs(want).max(), 1.0))
    G = rng.standard_normal((n, w))
    x, X = np.zeros(n), np.zeros((N, n))
    for k in range(N):
        X[k] = x
        x = A @ x + G @ sig[k]
    np.testing.assert_allclose(_state(A, G, sig, None), X, rtol=0, atol=1e-12 * max(np.abs(X).max(), 1.0))


# -- a warm start: the fit from the last estimate is the fit from the design model -----------------------
def _data(true: pc.DiscreteSystem, N: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((N, true.m))
    x, y = np.zeros(true.n), np.zeros((N, true.p))
    for k in range(N):
        y[k] = true.C @ x + 0.01 * rng.standard_normal(true.p)
        x = true.A @ x + true.B @ u[k]
    return u, y


def test_a_warm_started_fit_is_the_cold_fit() -> None:
    # the 2x2 plant with A 15-25 % off: from the design model on 500 samples, and from the fit on the first
    # 455 (the schedule's 1.1) on the same 500; the two are one minimum: their distance in units of the
    # estimate's own standard deviations (|R d|, R the root of the information) is at most 1e-3 (Gauss-Newton
    # stops once a step lowers the residual by 1e-10 of itself: about 1e-7 of a residual of N p = 1000)
    true = PLANT.with_matrices(A=A3 * np.array([[1.0, 1.2, 1.0], [1.25, 0.85, 1.0], [1.0, 1.0, 1.15]]))
    anc = index_anchor(PLANT)
    u, y = _data(true, 500, 3)
    V = 1e-4 * np.eye(2)
    cold = oe_estimate_channels(anc.theta0, anc, u, None, y, V)
    first = oe_estimate_channels(anc.theta0, anc, u[:455], None, y[:455], V)
    assert cold is not None and first is not None
    warm = oe_estimate_channels(first.theta, anc, u, None, y, V)
    assert warm is not None and cold.root is not None
    assert np.linalg.norm(cold.root @ (warm.theta - cold.theta)) < 1e-3
    assert abs(warm.sigma2 - cold.sigma2) < 1e-6 * cold.sigma2
    # one channel (I12), the lightly damped plant with its poles moved to 0.9 +- 0.25 j
    a_true = np.array([-1.8, 0.8725])
    th_true = np.r_[a_true, 0.1, 0.05]
    uu = np.random.default_rng(5).standard_normal(600)
    yy = signal.lfilter(np.r_[0.0, th_true[2:]], np.r_[1.0, a_true], uu)
    yy = yy + 0.01 * np.random.default_rng(6).standard_normal(600)
    th0 = np.array([-1.9, 0.9425, 0.1, 0.05])
    cold1 = oe_estimate(th0, 2, uu, yy)
    first1 = oe_estimate(th0, 2, uu[:546], yy[:546])
    assert cold1 is not None and first1 is not None
    warm1 = oe_estimate(first1.theta, 2, uu, yy)
    assert warm1 is not None and cold1.root is not None
    assert np.linalg.norm(cold1.root @ (warm1.theta - cold1.theta)) < 1e-3
    np.testing.assert_allclose(cold1.theta, th_true, atol=0.05)  # and it is the plant's, to its noise


# -- the schedule ------------------------------------------------------------------------------------------
def test_the_schedule_holds_until_the_stated_sample_count_and_not_on_an_unstable_loop() -> None:
    true = PLANT.with_matrices(A=A3 * np.array([[1.0, 1.2, 1.0], [1.25, 0.85, 1.0], [1.0, 1.0, 1.15]]))
    st = pc.design_self_tuning(PLANT, **DESIGN, estimator=study_filter(PLANT))
    anc = st.anchor
    assert isinstance(anc, IndexAnchor)
    u, y = _data(true, 400, 7)
    est = oe_estimate_channels(anc.theta0, anc, u, None, y, 1e-4 * np.eye(2))
    assert est is not None
    rt = st.runtime()
    q = rt._free_coefficients()
    # a check at sample k sees k + 1 samples: the last fit at sample 400 (401 samples), the next one due
    # at 1.1 x 401 = 441.1, the first check with 442 samples or more (sample 450)
    rt._oe, rt._oe_at, rt._oe_moved = est, 401, 401
    rt._yh = [np.zeros(2)] * 441
    held = rt._output_error_held(q)
    assert "held" in held and "442" in held
    rt._yh = [np.zeros(2)] * 442
    assert rt._output_error_held(q) == ""  # due at OE_SCHEDULE x the last fit's samples
    rt._yh = [np.zeros(2)] * 441
    # an early fit (fewer than 20 samples per coefficient since the reference moved) is never held
    rt._oe_moved = MIN_SAMPLES_PER_PARAMETER * q - 1
    assert rt._output_error_held(q) == ""
    rt._oe_moved = MIN_SAMPLES_PER_PARAMETER * q
    assert rt._output_error_held(q) != ""
    rt._oe_moved = 401
    # the loop in force unstable on the held fit: no waiting
    unstable = PLANT.with_matrices(B=-2.0 * B3)  # the inputs reversed: positive feedback
    theta_u = anc.coordinates(unstable)
    assert not loop_radius(rt.controller, rt.filter, *anc.canonical(theta_u)) < 1.0
    rt._oe = replace(est, theta=theta_u)
    assert rt._output_error_held(q) == ""
    rt._oe = None
    assert rt._output_error_held(q) == ""  # no fit that described the data yet


def _fits(monkeypatch: pytest.MonkeyPatch, name: str) -> list[tuple[int, bool]]:
    """Record ``(samples, described the data)`` of every call of the runtime's output-error fit ``name``."""
    calls: list[tuple[int, bool]] = []
    real = getattr(output_tuning, name)

    def spy(*args: Any, **kwargs: Any) -> Any:
        est = real(*args, **kwargs)
        N = np.asarray(args[2]).shape[0]
        calls.append((N, est is not None))
        return est

    monkeypatch.setattr(output_tuning, name, spy)
    return calls


@pytest.mark.parametrize("plant", ["2x2", "siso"])
def test_a_run_refits_on_the_schedule_and_still_learns(plant: str, monkeypatch: pytest.MonkeyPatch) -> None:
    if plant == "2x2":
        nominal = PLANT
        true = PLANT.with_matrices(A=A3 * np.array([[1.0, 1.2, 1.0], [1.25, 0.85, 1.0], [1.0, 1.0, 1.15]]))
        calls = _fits(monkeypatch, "oe_estimate_channels")
    else:
        nominal = SISO
        true = pc.DiscreteSystem.from_control(ct.tf([0.1, 0.05], [1.0, -1.8, 0.8725], DT))
        calls = _fits(monkeypatch, "oe_estimate")
    st = pc.design_self_tuning(nominal, **DESIGN, estimator=study_filter(nominal))
    rt = st.runtime()
    steps = 1500
    r = square_references(steps, nominal.p)
    noise = pc.NoiseSpec(std=0.01, seed=11)
    res = pc.simulate(true, rt, r, noise=noise, on_divergence="flag")
    held = [k for k, code, detail in rt.log if "held" in detail]
    assert held and all(code == 6 for _, code, detail in rt.log if "held" in detail)
    assert any(code == 1 and detail.startswith("output-error") for _, code, detail in rt.log)
    # every fit after one that described the data is at OE_SCHEDULE x its samples or later, but for the
    # triggers (the loop in force unstable on the held fit: none here, the loop stays stable on the plant)
    sizes = [N for N, _ in calls]
    assert len(sizes) < 0.3 * (steps // st.redesign_every)
    described = [N for N, ok in calls if ok]
    regular = MIN_SAMPLES_PER_PARAMETER * (rt._free_coefficients() if plant == "2x2" else 2 * nominal.n)
    moved_at = 40  # the reference (its preview window of 10) first moves at sample 50 - 10
    for a, b in itertools.pairwise(described):
        assert b >= OE_SCHEDULE * a or a - moved_at < regular, (a, b)  # or a was an early fit
    # and it learns: the last third within 10 % of the oracle (the output-feedback design of the true plant)
    oracle = pc.estimator.with_estimator(pc.design_preview(true, **DESIGN), study_filter(true), integrate=st.integrate)
    ro = pc.simulate(true, oracle, r, start="positional", noise=noise, on_divergence="flag")
    tail = slice(steps - steps // 3, steps)
    iae = lambda run: float(np.abs(run.y[tail] - r[tail]).sum())  # noqa: E731
    assert not res.diverged and iae(res) < 1.10 * iae(ro)
