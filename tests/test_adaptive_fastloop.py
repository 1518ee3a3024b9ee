"""The compiled adaptive loop against the plain loop of AdaptiveRuntime, with and without numba.

Reference: the plain loop written out below (``plain_loop``), one ``AdaptiveRuntime.step``
per sample exactly as :mod:`previewctl.simulation` documents it. Both implementations of
:mod:`previewctl.adaptive.kernels.loop` (the numba kernel and the numpy fallback) must give its
numbers to 1e-12 of each signal's scale, on every error model, law and robust option, with
noise, saturation and disturbances, and flag a divergence at the same step for the same reason.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import previewctl as pc
from previewctl.adaptive.kernels import _compiled as _loop_compiled
from previewctl.adaptive.kernels import loop as fastloop
from previewctl.adaptive.kernels.loop import simulate_adaptive_linear

# the numba kernels compile (cold: about a minute) in one xdist worker, once per run; the
# other tests of the group load them from numba's cache (pyproject: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("numba")

needs_numba = pytest.mark.skipif(not fastloop.HAVE_NUMBA, reason="numba is not installed (optional extra 'fast')")
BACKENDS = ["numpy", pytest.param("numba", marks=needs_numba)]
TOL = 1e-12
SERVO = pc.models.servomechanism()


# -- the reference: the plain loop, written out ---------------------------------------------
def plain_loop(plant: pc.DiscreteSystem, design: Any, r: np.ndarray, **kw: Any) -> dict[str, Any]:
    """For k: check x(k); y_m = C x + D u_p(k-1) + n_y; u = runtime.step(x + n_x, y_m, r(k..k+h), d(k..k+h));
    u = sat(u); u_p = u + w_u; y = C x + D u_p; x(k+1) = A x + B u_p + E d(k) + w_x."""
    rt = design.runtime()
    r = r.reshape(len(r), -1)
    N, h1, n, m, p = len(r), design.horizon + 1, plant.n, plant.m, plant.p
    pad = lambda a: np.vstack([a, np.repeat(a[-1:], h1, axis=0)])  # noqa: E731 - last value held
    r_pad = pad(r)
    d = kw.get("disturbance")
    d_pad = pad(np.zeros((N, plant.l)) if d is None else np.reshape(d, (N, plant.l)))
    zeros = lambda c: np.zeros((N, c))  # noqa: E731
    ny, nx = kw.get("noise", zeros(p)), kw.get("state_noise", zeros(n))
    wu = np.broadcast_to(kw.get("input_disturbance", 0.0), (N, m))
    wx = np.broadcast_to(kw.get("state_disturbance", np.zeros(n)), (N, n))
    lo, hi = kw.get("u_min", -np.inf), kw.get("u_max", np.inf)
    bound = kw.get("divergence_bound", 1e8)
    x = np.array(kw.get("x0", np.zeros(n)), dtype=float)
    u_prev = np.zeros(m)
    rows: dict[str, list[Any]] = {k: [] for k in ("x", "u", "y", "y_measured")}
    recs: list[dict[str, Any]] = []
    stop, reason = None, ""
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(N):
            if not np.all(np.isfinite(x)):
                stop, reason = k, "the state is not finite"
                break
            if np.abs(x).max() > bound:
                stop, reason = k, f"|x| exceeded divergence_bound = {bound:g}"
                break
            ym = plant.C @ x + plant.D @ u_prev + ny[k]
            dw = d_pad[k : k + h1] if plant.l else None
            uc = rt.step(x + nx[k], ym, r_pad[k : k + h1], dw)
            if not np.all(np.isfinite(uc)):
                stop, reason = k, "the controller returned a non-finite u"
                break
            u = np.clip(uc, lo, hi)
            up = u + wu[k]
            y = plant.C @ x + plant.D @ up
            if not np.all(np.isfinite(y)):
                stop, reason = k, "the output is not finite"
                break
            for key, v in (("x", x), ("u", u), ("y", y), ("y_measured", ym)):
                rows[key].append(v)
            recs.append(rt.record())
            x = plant.A @ x + plant.B @ up + plant.E @ d_pad[k] + wx[k]
            u_prev = up
    cols = {"x": n, "u": m, "y": p, "y_measured": p}
    out: dict[str, Any] = {k: np.array(v).reshape(len(v), cols[k]) for k, v in rows.items()}
    for key in recs[0] if recs else ():
        out[key] = np.array([rec[key] for rec in recs])
    out.update(diverged_at=stop, reason=reason)
    return out


def assert_same(fast: dict[str, Any], ref: dict[str, Any]) -> None:
    assert fast["diverged_at"] == ref["diverged_at"]
    assert fast["reason"] == ref["reason"]
    if ref["x"].shape[0] == 0:  # stopped at k = 0: no rows, no records
        assert all(np.shape(fast[k])[0] == 0 for k in ("x", "u", "y", "gains", "ePe"))
        return
    for key in ("x", "u", "y", "y_measured", "gains", "ePe", "lyapunov", "lyapunov_parameter"):
        assert (key in fast) == (key in ref), key
        if key in ref:
            a, b = np.asarray(fast[key]), np.asarray(ref[key])
            assert a.shape == b.shape, key
            # non-finite entries (a run on its way out) in the same places; the rest to TOL of the scale
            fin = np.isfinite(b)
            np.testing.assert_array_equal(np.isfinite(a), fin, err_msg=key)
            np.testing.assert_array_equal(a[~fin], b[~fin], err_msg=key)
            scale = max(1.0, float(np.abs(b[fin]).max())) if fin.any() else 1.0
            np.testing.assert_allclose(a[fin], b[fin], rtol=0, atol=TOL * scale, err_msg=key)
    if "condition14_ok" in ref:
        np.testing.assert_array_equal(fast["condition14_ok"], ref["condition14_ok"])


# -- the cases: every error model, law and robust option ----------------------------------------
def square(N: int, period: int, amp: float = 1.0) -> np.ndarray:
    return amp * np.sign(np.sin(np.arange(N) * 2 * np.pi / period))


def cart_table(zc: float = 0.814) -> pc.DiscreteSystem:
    # state [c, c', c''], jerk input, ZMP p = c - (zc/g) c'', exact ZOH of the triple integrator
    dt, g = 0.005, 9.81
    A = np.array([[1, dt, dt**2 / 2], [0, 1, dt], [0, 0, 1]])
    B = np.array([[dt**3 / 6], [dt**2 / 2], [dt]])
    return pc.DiscreteSystem(A, B, np.array([[1.0, 0.0, -zc / g]]), dt=dt)


def mimo() -> pc.DiscreteSystem:
    rng = np.random.default_rng(3)
    return pc.DiscreteSystem.from_continuous(
        0.5 * rng.standard_normal((3, 3)), rng.standard_normal((3, 2)), rng.standard_normal((2, 3)), dt=0.1
    )


def _noise(seed: int, N: int, c: int, std: float) -> np.ndarray:
    return np.random.default_rng(seed).standard_normal((N, c)) * std


Case = tuple[pc.DiscreteSystem, Any, np.ndarray, dict[str, Any]]


def _cases() -> dict[str, Callable[[], Case]]:
    s = SERVO
    b6, b5, b7 = (s.with_matrices(B=f * s.B) for f in (0.6, 0.5, 0.7))
    stiff = pc.models.servomechanism(stiffness=2.0, inertia_load=1.5)
    scalar, scalar_t = pc.DiscreteSystem(0.9, 0.5, 1.0, dt=1.0), pc.DiscreteSystem(0.9, 0.25, 1.0, dt=1.0)
    sE = s.with_matrices(E=np.array([[0.0], [0.0], [0.0], [0.2]]))
    sE7 = sE.with_matrices(B=0.7 * s.B)
    d = 0.3 * np.sin(np.arange(500) * 0.05)
    mm = mimo()
    mm_t = mm.with_matrices(B=mm.B @ np.array([[0.8, 0.1], [0.0, 1.2]]))
    r2 = np.c_[square(400, 100), 0.5 * square(400, 170)]
    rng = np.random.default_rng(0)
    M = rng.standard_normal((8, 8))
    dense = 0.01 * (M @ M.T / 8 + np.eye(8))
    step = np.r_[np.zeros(25), np.ones(375)]
    apc7: dict[str, Any] = {"Q": 20, "R": 1, "horizon": 7}
    walk = 0.1 * (np.arange(500) // 160)
    return {
        "mrac-normalized-ideal": lambda: (b6, pc.design_mrac(s, Q=20, R=1, Gamma=10.0).with_plant(b6), square(500, 200), {}),
        "mrac-paper-ideal": lambda: (b6, pc.design_mrac(s, Q=20, R=1, Gamma=1.0, law="paper").with_plant(b6), square(500, 200), {}),
        "mrac-projection": lambda: (b5, pc.design_mrac(s, Q=20, R=1, Gamma=5.0, projection=0.5), square(500, 300), {}),
        "mrac-paper-projection-sigma": lambda: (
            b5, pc.design_mrac(s, Q=20, R=1, Gamma=1.0, law="paper", projection=0.5, sigma=1e-3), square(500, 300), {}),
        "mrac-sigma-noise": lambda: (
            scalar, pc.design_mrac(scalar, Q=1, R=1, Gamma=2.0, sigma=1e-2), np.ones(1500),
            {"state_noise": _noise(7, 1500, 1, 0.05), "noise": _noise(8, 1500, 1, 0.01)}),
        "mrac-dead-zone-noise": lambda: (
            scalar_t, pc.design_mrac(scalar, Q=1, R=1, Gamma=2.0, dead_zone=0.1), square(1500, 100),
            {"state_noise": _noise(7, 1500, 1, 0.05)}),
        "apc-tracking-normalized": lambda: (stiff, pc.design_apc(s, **apc7, gamma=27.36, Gamma=0.01), step, {}),
        "apc-tracking-paper": lambda: (stiff, pc.design_apc(s, **apc7, gamma=27.36, Gamma=1e-3, law="paper"), step, {}),
        "apc-tracking-all-dead-zone-projection": lambda: (
            stiff, pc.design_apc(s, **apc7, Gamma=0.01, adapt="all", dead_zone=1e-3, projection=2.0), square(500, 150), {}),
        "apc-tracking-dense-gamma": lambda: (stiff, pc.design_apc(s, **apc7, Gamma=dense, projection=1.0), square(500, 150), {}),
        "apc-nominal-ideal": lambda: (
            b7, pc.design_apc(s, **apc7, Gamma=0.2, error_model="nominal", adapt="all").with_plant(b7), square(500, 150), {}),
        "apc-nominal-plain-form": lambda: (
            b7, pc.design_apc(s, **apc7, Gamma=0.2, error_model="nominal", form="plain", adapt="all").with_plant(b7),
            square(500, 150), {}),
        "apc-nominal-paper-sigma": lambda: (
            b7, pc.design_apc(s, **apc7, Gamma=0.01, error_model="nominal", law="paper", sigma=1e-3), square(500, 150), {}),
        "apc-saturation-disturbances-noise": lambda: (
            stiff, pc.design_apc(s, **apc7, Gamma=0.01), square(500, 150),
            {"u_min": -0.8, "u_max": 0.8, "input_disturbance": 0.05, "state_disturbance": np.array([0, 0, 1e-3, 0]),
             "noise": _noise(1, 500, 1, 0.01), "state_noise": _noise(2, 500, 4, 1e-3), "x0": np.array([0.1, 0, 0, 0])}),
        "apc-disturbance-preview-tracking": lambda: (
            sE, pc.design_apc(sE, **apc7, Gamma=0.01, preview_disturbance=True), square(500, 150), {"disturbance": d}),
        "apc-disturbance-preview-nominal": lambda: (
            sE7, pc.design_apc(sE, **apc7, Gamma=0.1, preview_disturbance=True, error_model="nominal", adapt="all").with_plant(sE7),
            square(500, 150), {"disturbance": d}),
        "apc-plant-with-D": lambda: (stiff.with_matrices(D=0.05), pc.design_apc(s, **apc7, Gamma=0.01), square(500, 150), {}),
        "apc-gamma-zero": lambda: (stiff, pc.design_apc(s, **apc7, Gamma=0.0), square(500, 150), {}),
        "mimo-mrac": lambda: (mm_t, pc.design_mrac(mm, Q=10 * np.eye(2), R=np.eye(2), Gamma=1.0).with_plant(mm_t), r2, {}),
        "mimo-apc-tracking": lambda: (mm_t, pc.design_apc(mm, Q=10 * np.eye(2), R=np.eye(2), horizon=5, Gamma=0.01), r2, {}),
        "mimo-apc-nominal": lambda: (
            mm_t, pc.design_apc(mm, Q=10 * np.eye(2), R=np.eye(2), horizon=5, Gamma=0.05, error_model="nominal",
                                adapt="all").with_plant(mm_t), r2, {}),
        "cart-table-h320": lambda: (cart_table(0.9), pc.design_apc(cart_table(), Q=1, R=1e-6, horizon=320, Gamma=0.01), walk, {}),
        # divergence: a wrong-signed input gain (|x| > 1e8), a small bound, and the non-finite checks
        "diverges-unstable-plant": lambda: (
            pc.models.servomechanism(input_gain=1.0), pc.design_mrac(s, Q=20, R=1, Gamma=0.1), square(500, 150), {}),
        "diverges-small-bound": lambda: (stiff, pc.design_apc(s, **apc7, Gamma=0.01), square(500, 150), {"divergence_bound": 3.0}),
        "diverges-state-not-finite": lambda: (
            pc.DiscreteSystem(1e200, 0.5, 1.0, dt=1.0), pc.design_mrac(scalar, Q=1, R=1, Gamma=0.0), np.ones(50),
            {"x0": np.array([1.0]), "divergence_bound": np.inf}),
        "diverges-output-not-finite": lambda: (
            pc.DiscreteSystem(0.9, 0.5, 1.0, D=1e308, dt=1.0), pc.design_mrac(scalar, Q=1, R=1, Gamma=0.0), 100 * np.ones(50),
            {"divergence_bound": np.inf}),
        "diverges-non-finite-u": lambda: (
            pc.DiscreteSystem(1e200, 0.5, 1.0, dt=1.0), pc.design_mrac(scalar, Q=1, R=1, Gamma=1.0), np.ones(50),
            {"x0": np.array([1.0]), "divergence_bound": np.inf}),
    }


CASES = _cases()
_REF: dict[str, tuple[Case, dict[str, Any]]] = {}


def reference(name: str) -> tuple[Case, dict[str, Any]]:
    if name not in _REF:
        case = CASES[name]()
        plant, design, r, kw = case
        _REF[name] = (case, plain_loop(plant, design, r, **kw))
    return _REF[name]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", list(CASES))
def test_fast_loop_equals_the_plain_loop(name: str, backend: str) -> None:
    (plant, design, r, kw), ref = reference(name)
    fast = simulate_adaptive_linear(plant, design, r, backend=backend, **kw)  # type: ignore[arg-type]
    assert_same(fast, ref)
    assert (ref["diverged_at"] is not None) == name.startswith("diverges")


def test_every_stop_reason_is_covered() -> None:
    reasons = {reference(name)[1]["reason"].split(" =")[0] for name in CASES if name.startswith("diverges")}
    assert reasons == {
        "|x| exceeded divergence_bound", "the state is not finite", "the controller returned a non-finite u",
        "the output is not finite",
    }


@pytest.mark.parametrize("backend", BACKENDS)
def test_chaotic_divergence_is_flagged_at_the_same_step(backend: str) -> None:
    # eq (15) with a large Gamma: the loop amplifies round-off ~3x per sample on its way to 1e8, so the
    # last samples before the blow-up depend on the order of the sums (BLAS against the kernel's
    # loops): 3^37 times a round-off of 1e-16 is a difference of about 5 % at the end, and the sample
    # where |x| passes the bound can move by one (37 against 38 under numpy 2.5 and Python 3.12); the
    # reason does not
    r = square(400, 100)
    design = pc.design_mrac(SERVO, Q=20, R=1, Gamma=50.0, law="paper")
    ref = plain_loop(SERVO, design, r)
    fast = simulate_adaptive_linear(SERVO, design, r, backend=backend)  # type: ignore[arg-type]
    # the plain loop's own step moves with the BLAS build's round-off (37 under numpy 2.2's OpenBLAS,
    # 36 under numpy 2.4's): it must diverge within the first period, and the kernel at the same step
    assert ref["diverged_at"] is not None and 25 <= ref["diverged_at"] <= 50
    assert fast["diverged_at"] is not None and abs(fast["diverged_at"] - ref["diverged_at"]) <= 1
    assert fast["reason"].split(" =")[0] == ref["reason"].split(" =")[0] == "|x| exceeded divergence_bound"
    np.testing.assert_allclose(fast["u"][:8], ref["u"][:8], rtol=0, atol=TOL * np.abs(ref["u"][:8]).max())


@pytest.mark.parametrize("backend", BACKENDS)
def test_seeded_noise_spec_matches_simulate(backend: str) -> None:
    # second route: simulate's own plain loop (fast=False), with NoiseSpec noise drawn by simulate
    plant = pc.models.servomechanism(stiffness=2.0)
    design = pc.design_apc(SERVO, Q=20, R=1, horizon=7, Gamma=0.01, dead_zone=1e-3)
    kw: dict[str, Any] = {"noise": pc.NoiseSpec(std=0.02, seed=11), "state_noise": pc.NoiseSpec(std=1e-3, seed=12)}
    r = square(600, 150)
    ref = pc.simulate(plant, design, r, fast=False, **kw)
    fast = simulate_adaptive_linear(plant, design, r, backend=backend, **kw)  # type: ignore[arg-type]
    assert_same(fast, {"x": ref.x, "u": ref.u, "y": ref.y, "y_measured": ref.y_measured, **ref.extra,
                       "diverged_at": None, "reason": ""})
    np.testing.assert_array_equal(fast["t"], ref.t)
    np.testing.assert_allclose(fast["e"], ref.e, rtol=0, atol=TOL * 10)


@pytest.mark.parametrize("backend", BACKENDS)
def test_gain_stride_and_no_gains(backend: str) -> None:
    (plant, design, r, kw), ref = reference("apc-tracking-normalized")
    every = simulate_adaptive_linear(plant, design, r, backend=backend)  # type: ignore[arg-type]
    strided = simulate_adaptive_linear(plant, design, r, gain_stride=7, backend=backend)  # type: ignore[arg-type]
    none = simulate_adaptive_linear(plant, design, r, record_gains=False, backend=backend)  # type: ignore[arg-type]
    np.testing.assert_array_equal(strided["gains"], every["gains"][::7])
    assert "gains" not in none
    for key in ("x", "u", "ePe"):
        np.testing.assert_array_equal(none[key], every[key])
        np.testing.assert_array_equal(strided[key], every[key])
    # a diverged run keeps the strided rows up to the last good sample
    (plant, design, r, kw), ref = reference("diverges-small-bound")
    out = simulate_adaptive_linear(plant, design, r, gain_stride=2, backend=backend, **kw)  # type: ignore[arg-type]
    assert out["gains"].shape[0] == -(-ref["diverged_at"] // 2)


def test_auto_uses_numpy_when_numba_is_missing(monkeypatch: pytest.MonkeyPatch) -> None:
    def no_kernel(*args: Any) -> None:
        raise AssertionError("the compiled kernel must not run without numba")

    monkeypatch.setattr(fastloop, "HAVE_NUMBA", False)
    monkeypatch.setattr(_loop_compiled, "loop", no_kernel)
    (plant, design, r, _), ref = reference("apc-tracking-normalized")
    assert_same(simulate_adaptive_linear(plant, design, r), ref)
    with pytest.raises(ImportError, match=r"backend='numba' needs numba: pip install 'previewctl\[fast\]'"):
        simulate_adaptive_linear(plant, design, r, backend="numba")


def test_without_numba_installed(tmp_path: Any) -> None:
    # a fresh interpreter in which `import numba` fails: the package imports and the loop runs in numpy
    out = tmp_path / "run.npz"
    code = (
        "import sys; sys.modules['numba'] = None\n"
        "import numpy as np, previewctl as pc\n"
        "from previewctl.adaptive.kernels import loop as fastloop\n"
        "s = pc.models.servomechanism()\n"
        "d = pc.design_apc(s, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.01)\n"
        "plant = pc.models.servomechanism(stiffness=2.0, inertia_load=1.5)\n"
        "res = fastloop.simulate_adaptive_linear(plant, d, np.r_[np.zeros(25), np.ones(375)])\n"
        f"np.savez({str(out)!r}, have=fastloop.HAVE_NUMBA, **{{k: res[k] for k in ('x', 'u', 'y', 'y_measured', 'gains', 'ePe')}})\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    _, ref = reference("apc-tracking-normalized")
    with np.load(out) as got:
        assert not bool(got["have"])
        assert_same({k: got[k] for k in got.files if k != "have"} | {"diverged_at": None, "reason": ""}, ref)


@pytest.mark.parametrize("name", ["apc-nominal-ideal", "mrac-paper-projection-sigma", "apc-disturbance-preview-nominal"])
def test_kernel_source_as_plain_python(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    # the kernel's own source run uncompiled (as it is wherever numba is missing): the same numbers
    for fn in ("loop", "_matvec", "_quad", "_dot", "_regressor", "_gamma_times", "_norm2", "_update"):
        obj = getattr(_loop_compiled, fn)
        monkeypatch.setattr(_loop_compiled, fn, getattr(obj, "py_func", obj))
    monkeypatch.setattr(fastloop, "HAVE_NUMBA", True)
    (plant, design, r, kw), _ = reference(name)
    kw = {k: v[:40] if k == "disturbance" else v for k, v in kw.items()}
    ref = plain_loop(plant, design, r[:40], **kw)
    assert_same(simulate_adaptive_linear(plant, design, r[:40], backend="numba", **kw), ref)


# -- bad input ------------------------------------------------------------------------------------
def test_bad_input() -> None:
    design = pc.design_apc(SERVO, Q=20, R=1, horizon=7, Gamma=0.01)
    r = np.ones(20)
    with pytest.raises(ValueError, match=r"backend must be one of \('auto', 'numba', 'numpy'\)"):
        simulate_adaptive_linear(SERVO, design, r, backend="fortran")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="gain_stride must be a positive integer"):
        simulate_adaptive_linear(SERVO, design, r, gain_stride=0)
    with pytest.raises(ValueError, match=r"plant sizes \(n, m, p\) = \(3, 1, 1\) differ from the design's \(4, 1, 1\)"):
        simulate_adaptive_linear(cart_table(), design, r)
    sE = SERVO.with_matrices(E=np.ones((4, 1)))
    dprev = pc.design_apc(sE, Q=20, R=1, horizon=7, Gamma=0.01, preview_disturbance=True)
    with pytest.raises(ValueError, match=r"the design previews l = 1 disturbances, the plant has 0"):
        simulate_adaptive_linear(SERVO, dprev, r)
    with pytest.raises(TypeError, match="design must be an AdaptiveController"):
        simulate_adaptive_linear(SERVO, pc.design_preview(SERVO, Q=20, R=1, horizon=7), r)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match='divergence_bound must be "auto" or a positive number'):
        simulate_adaptive_linear(SERVO, design, r, divergence_bound=0.0)
