"""Walking pattern generation by ZMP preview control (issue 6).

Layers, each reference named where it is used:
1. closed forms: the cart-table sampling, the support-polygon distances, the ZMP
   reference of a plan, ``Kd[1] = -Ki`` of the error system;
2. outside references: the preview-gain formulas of Katayama et al. (1985) as
   written in Kajita et al. (2003) (a 4 x 4 DARE and matrix powers, the route most
   labs hand-roll), the qualitative gain shape of Kajita 2003 (decay to ~0 by 1.6 s),
   and ``pc.simulate`` for the closed loop;
3. behaviour: ZMP tracking, CoM convergence, the ZMP inside the support polygon,
   mismatch, H-infinity, bad plans and configurations rejected.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla
from _helpers import run_script
from click.testing import CliRunner

import previewctl as pc
import previewctl.walking as walking
from previewctl.runtime import runtime_for
from previewctl.walking.cli import CSV_COLUMNS, walk
from previewctl.walking.config import ConfigError, parse_config
from previewctl.walking.support import convex_hull, rectangle, signed_distance

ZC, DT = 0.814, 0.005  # Kajita et al. 2003: HRP-2's CoM height, 5 ms sampling
G = walking.GRAVITY
BENCH = Path(__file__).resolve().parent.parent / "benchmarks"
EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "walk.toml"


@pytest.fixture(scope="module")
def nominal() -> walking.WalkResult:
    """Six steps of 0.3 m, the defaults of Kajita 2003 (Q = 1, R = 1e-6, 1.6 s preview)."""
    return walking.generate_walk(walking.straight_walk(6, stride=0.3, width=0.2), zc=ZC)


def rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


# -- 1. the model ---------------------------------------------------------------
def test_cart_table_is_the_exact_sampling_of_the_triple_integrator() -> None:
    T, zc, g = 0.01, 0.8, 9.81
    sys = walking.cart_table(zc=zc, dt=T, g=g)
    # closed form of exp(A T) and int_0^T exp(A s) B ds for A = shift, B = e3 (Kajita 2003)
    np.testing.assert_allclose(sys.A, [[1, T, T**2 / 2], [0, 1, T], [0, 0, 1]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(sys.B.ravel(), [T**3 / 6, T**2 / 2, T], rtol=1e-14)
    # the ZMP of the cart-table: p = c - (zc / g) c''
    np.testing.assert_allclose(sys.C.ravel(), [1.0, 0.0, -zc / g], rtol=1e-15)
    # second route: the library's zero-order hold (matrix exponential, Van Loan 1978)
    zoh = pc.DiscreteSystem.from_continuous(np.diag([1.0, 1.0], 1), [0.0, 0.0, 1.0], [1.0, 0.0, -zc / g], dt=T)
    np.testing.assert_allclose(sys.A, zoh.A, atol=1e-14)
    np.testing.assert_allclose(sys.B, zoh.B, rtol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"zc": 0.0, "dt": DT}, "zc must be a positive"),
        ({"zc": -0.8, "dt": DT}, "zc must be a positive"),
        ({"zc": ZC, "dt": 0.0}, "dt must be a positive"),
        ({"zc": ZC, "dt": DT, "g": -9.8}, "g must be a positive"),
        ({"zc": "tall", "dt": DT}, "zc must be a positive number"),
    ],
)
def test_cart_table_rejects_bad_parameters(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        walking.cart_table(**kwargs)


# -- 2. the gains ----------------------------------------------------------------
def test_structured_gains_match_the_augmented_riccati_solve() -> None:
    # two routes of design_preview: h = 160 at 10 ms (1.6 s), augmented order 164
    kw = {"zc": ZC, "dt": 0.01, "preview": 1.6}
    s = walking.design_walk_controller(**kw)
    a = walking.design_walk_controller(**kw, method="augmented")
    assert s.horizon == a.horizon == 160 and a.route == "augmented"
    for name in ("Kx", "Ki", "Kd"):
        assert rel_diff(getattr(s, name), getattr(a, name)) < 1e-8, name


def test_gains_match_the_textbook_formulas_of_kajita_2003() -> None:
    """Katayama et al. 1985's servo as Kajita 2003 writes it, computed the hand-rolled way.

    Error system x~ = [e; dx]: A~ = [[1, C A], [0, A]], B~ = [C B; B], I~ = [1; 0; 0; 0],
    P from the 4 x 4 DARE with Q~ = diag(Qe, 0, 0, 0); then G_I, G_x from
    (R + B~'P B~)^-1 B~' P A~, and G_p(1) = -G_I,
    G_p(j) = -(R + B~'P B~)^-1 B~' (A_c')^(j-1) P I~, A_c = A~ - B~ [G_I G_x];
    law u = -G_I sum e - G_x x - sum_j G_p(j) p_ref(k+j).
    """
    sys = walking.cart_table(zc=ZC, dt=DT)
    A, B, C = sys.A, sys.B, sys.C
    At = np.block([[np.eye(1), C @ A], [np.zeros((3, 1)), A]])
    Bt = np.vstack([C @ B, B])
    It = np.array([[1.0], [0.0], [0.0], [0.0]])
    Qe, R, h = 1.0, 1e-6, 320
    P = sla.solve_discrete_are(At, Bt, np.diag([Qe, 0.0, 0.0, 0.0]), R * np.eye(1))
    S = R + Bt.T @ P @ Bt
    Gfull = np.linalg.solve(S, Bt.T @ P @ At)
    G_I, G_x = Gfull[0, 0], Gfull[0, 1:]
    Ac = At - Bt @ Gfull
    Gp = np.empty(h + 1)
    X = P @ It
    for j in range(1, h + 1):
        Gp[j] = -np.linalg.solve(S, Bt.T @ X)[0, 0]
        X = Ac.T @ X
    assert Gp[1] == pytest.approx(-G_I, rel=1e-10)  # Kajita 2003: G_p(1) = -G_I

    ctrl = walking.design_walk_controller(zc=ZC, dt=DT, preview=1.6, Q=Qe, R=R)
    assert ctrl.horizon == h
    # previewctl's signs: Ki = -G_I, Kx = -G_x, Kd[j] = -G_p(j)
    assert ctrl.Ki[0, 0] == pytest.approx(-G_I, rel=1e-7)
    np.testing.assert_allclose(ctrl.Kx.ravel(), -G_x, rtol=1e-7)
    np.testing.assert_allclose(ctrl.Kd[1:, 0, 0], -Gp[1:], rtol=1e-6, atol=1e-9 * abs(G_I))


def test_preview_gain_shape_of_kajita_2003() -> None:
    """Kajita 2003 (zc = 0.814 m, 5 ms, Qe = 1, R = 1e-6): the preview gain dies out
    within about 1.6 s, which is why 1.6 s of preview suffices."""
    ctrl = walking.design_walk_controller(zc=ZC, dt=DT, preview=3.2)
    kd = ctrl.Kd[:, 0, 0]
    # error system closed form: the first preview gain is the integral gain, Kd[1] = -Ki
    assert kd[0] == 0.0 and kd[1] == pytest.approx(-ctrl.Ki[0, 0], rel=1e-10)
    # one sign, a peak in the first tenth of a second, then a monotone decay
    k_peak = int(np.argmax(kd))
    assert np.all(kd[1:] > 0.0) and k_peak * DT < 0.1
    assert np.all(np.diff(kd[k_peak:]) < 0.0)
    one_six = round(1.6 / DT)
    assert kd[one_six] < 0.01 * kd[k_peak]  # ~0 at 1.6 s (0.4 % of the peak)
    assert kd[one_six:].sum() < 0.01 * kd.sum()  # the tail beyond 1.6 s: < 1 % of the gain


def test_doubling_the_preview_beyond_1_6_s_changes_the_walk_by_under_a_millimetre() -> None:
    plan = walking.straight_walk(4)
    short, long = (walking.generate_walk(plan, zc=ZC, preview=p) for p in (1.6, 3.2))
    assert np.abs(short.com - long.com).max() < 1e-3
    half = walking.generate_walk(plan, zc=ZC, preview=0.8)
    assert np.abs(half.com - long.com).max() > 5e-3  # 0.8 s is visibly too short


# -- 1. footsteps, reference and support polygons ------------------------------------
def test_support_polygon_distances_closed_form() -> None:
    square = rectangle(0.0, 0.0, 0.0, 2.0, 2.0)
    pts = np.array([[0.0, 0.0], [0.9, 0.0], [1.0, 0.5], [3.0, 0.0], [4.0, 5.0]])
    # inside: distance to the nearest side; outside: to the nearest point (corner (1, 1) for the last)
    np.testing.assert_allclose(signed_distance(pts, square), [1.0, 0.1, 0.0, -2.0, -5.0], atol=1e-15)
    # a foot turned by 90 degrees has its length along y
    turned = rectangle(1.0, 2.0, np.pi / 2, 0.24, 0.14)
    np.testing.assert_allclose(np.ptp(turned, axis=0), [0.14, 0.24], atol=1e-15)
    # the hull of two side-by-side feet is the rectangle around both
    feet = np.vstack([rectangle(0, 0.1, 0, 0.24, 0.14), rectangle(0, -0.1, 0, 0.24, 0.14)])
    hull = convex_hull(feet)
    assert hull.shape == (4, 2)
    assert signed_distance(np.zeros((1, 2)), hull)[0] == pytest.approx(0.12)  # half the foot length


def test_zmp_reference_of_a_plan_closed_form() -> None:
    steps = (walking.Footstep(0, -0.1, "right"), walking.Footstep(0, 0.1, "left"),
             walking.Footstep(0.3, -0.1, "right"), walking.Footstep(0.3, 0.1, "left"))
    timing = walking.StepTiming(single=0.8, double=0.2, initial=1.0, final=1.0)
    # timeline: stand [0, 1), double [1, 1.2) to footstep 1, single [1.2, 2), double [2, 2.2) to
    # footstep 2, single [2.2, 3), double [3, 3.2) to the final midpoint, stand [3.2, 4.2]
    ref = {tr: walking.FootstepPlan(steps, timing=timing, transfer=tr) for tr in ("constant", "linear", "cubic")}
    plan = ref["cubic"]
    assert [p.kind for p in plan.phases] == ["standing", "double", "single", "double", "single", "double", "standing"]
    assert plan.duration == pytest.approx(4.2)
    assert plan.phases[2].swing == (0, 2) and plan.phases[2].feet == (1,)
    t = np.array([0.5, 1.05, 1.1, 1.15, 1.5, 2.1, 2.5, 3.1, 4.0, 9.0])
    # cubic transfer 3 s^2 - 2 s^3 at s = 1/4, 1/2, 3/4: 5/32, 1/2, 27/32
    cub = plan.zmp_reference(t)
    np.testing.assert_allclose(cub[:, 1], [0, 0.1 * 5 / 32, 0.05, 0.1 * 27 / 32, 0.1, 0.0, -0.1, -0.05, 0, 0], atol=1e-12)
    np.testing.assert_allclose(cub[:, 0], [0, 0, 0, 0, 0, 0.15, 0.3, 0.3, 0.3, 0.3], atol=1e-12)
    lin = ref["linear"].zmp_reference(t)
    np.testing.assert_allclose(lin[1:4, 1], [0.025, 0.05, 0.075], atol=1e-12)
    con = ref["constant"].zmp_reference(t)
    np.testing.assert_allclose(con[1:4, 1], [0.0, 0.1, 0.1], atol=1e-12)  # jumps at mid double support
    assert plan.final_midpoint.tolist() == [0.3, 0.0]


def test_straight_walk_layout() -> None:
    plan = walking.straight_walk(6, stride=0.25, width=0.18, first="left")
    xs = [f.x for f in plan.footsteps]
    assert xs == pytest.approx([0, 0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.25])
    assert [f.side for f in plan.footsteps] == ["left", "right"] * 4
    assert {round(f.y, 12) for f in plan.footsteps} == {0.09, -0.09}
    # 1 s standing + 6 x (0.2 + 0.8) + 0.2 + 1.5 s standing
    assert plan.duration == pytest.approx(1.0 + 6 * 1.0 + 0.2 + 1.5)


# -- 3. bad plans ----------------------------------------------------------------------
L0, R0 = walking.Footstep(0.0, 0.1, "left"), walking.Footstep(0.0, -0.1, "right")


@pytest.mark.parametrize(
    ("build", "match"),
    [
        (lambda: walking.FootstepPlan((L0, R0)), "at least 3 footsteps"),
        (lambda: walking.FootstepPlan((L0, R0, walking.Footstep(0.3, -0.1, "right"))), "sides must alternate"),
        (lambda: walking.FootstepPlan((L0, R0, walking.Footstep(0.1, 0.0, "left"))), "overlap"),
        (lambda: walking.straight_walk(4, width=0.1), r"footprints of footsteps\[0\].*overlap"),
        (lambda: walking.FootstepPlan((L0, R0, (0.3, 0.1, "left"))), r"footsteps\[2\] must be a Footstep"),
        (lambda: walking.FootstepPlan((L0, R0, L0), transfer="spline"), "transfer must be one of"),
        (lambda: walking.StepTiming(double=-0.1), "StepTiming.double must be a non-negative duration"),
        (lambda: walking.StepTiming(single=0.0), "StepTiming.single must be a positive duration"),
        (lambda: walking.StepTiming(final=float("nan")), "StepTiming.final must be finite"),
        (lambda: walking.Footprint(width=-0.1), "Footprint.width must be a positive length"),
        (lambda: walking.Footstep(0.0, 0.0, "middle"), "Footstep.side must be one of"),
        (lambda: walking.straight_walk(0), "n_steps must be an integer >= 1"),
    ],
)
def test_bad_plans_are_rejected(build: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        build()  # type: ignore[operator]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"zc": 0.0}, "zc must be a positive"),
        ({"zc": ZC, "zc_true": -1.0}, "zc_true must be a positive"),
        ({"zc": ZC, "dt": -0.005}, "dt must be a positive"),
        ({"zc": ZC, "preview": -1.0}, "preview must be a non-negative"),
        ({"zc": ZC, "start": "running"}, "start must be one of"),
    ],
)
def test_bad_generation_parameters_are_rejected(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        walking.generate_walk(walking.straight_walk(2), **kwargs)


# -- 3. the closed loop -------------------------------------------------------------------
@pytest.mark.parametrize("start", ["rest", "positional"])
def test_closed_loop_matches_pc_simulate(nominal: walking.WalkResult, start: str) -> None:
    """The vectorized loop against the library's simulator on the same controller.

    "positional" is the law of eq (2) as pc.simulate runs it; "rest" is the
    incremental law from u(-1) = 0 (IncrementalPreviewRuntime(initial="zero")).
    """
    walk_ = walking.generate_walk(nominal.plan, zc=ZC, controller=nominal.controller, start=start)
    origin = walk_.zmp_ref[0]
    plant = walking.cart_table(zc=ZC, dt=DT)
    ctrl = nominal.controller if start == "positional" else runtime_for(
        nominal.controller, implementation="incremental", initial="zero")
    for j in range(2):
        res = pc.simulate(plant, ctrl, walk_.zmp_ref[:, j] - origin[j],
                          **({"start": "positional"} if start == "positional" else {}))
        scale = np.abs(walk_.com[:, j] - origin[j]).max()
        assert np.abs(res.x[:, 0] + origin[j] - walk_.com[:, j]).max() < 1e-9 * scale
        assert np.abs(res.x[:, 1] - walk_.com_vel[:, j]).max() < 1e-9 * np.abs(walk_.com_vel).max()
        assert np.abs(res.y[:, 0] + origin[j] - walk_.zmp[:, j]).max() < 1e-9 * scale
        assert np.abs(res.u[:, 0] - walk_.jerk[:, j]).max() < 1e-9 * np.abs(walk_.jerk).max()


def test_nominal_walk_tracks_the_zmp_and_the_com_comes_to_rest(nominal: walking.WalkResult) -> None:
    w = nominal
    N = len(w.t)
    assert w.t[-1] == pytest.approx(w.plan.duration) and w.zmp.shape == w.com.shape == (N, 2)
    assert w.t[1] == pytest.approx(DT) and w.horizon == 320
    # ZMP tracking: within 5 mm everywhere, 3 mm once the start transient is over
    # (the foot is 140 mm wide: a few mm is what Kajita 2003's figures show)
    assert w.max_tracking_error < 5e-3
    assert w.tracking_error[w.t > 0.5].max() < 3e-3
    # the CoM ends at rest above the midpoint of the final two feet (1.5 m ahead)
    np.testing.assert_allclose(w.com[-1], w.plan.final_midpoint, atol=1e-3)
    assert np.abs(w.com_vel[-1]).max() < 2e-3 and np.abs(w.com_acc[-1]).max() < 1e-2
    # it starts at rest above the initial midpoint
    np.testing.assert_allclose(w.com[0], [0.0, 0.0], atol=1e-15)
    # the CoM sways less than the ZMP (the cart-table's low-pass behaviour)
    assert np.abs(w.com[:, 1]).max() < 0.8 * np.abs(w.zmp_ref[:, 1]).max()
    # the ZMP is the cart-table output of the returned state
    np.testing.assert_allclose(w.zmp, w.com - ZC / G * w.com_acc, atol=1e-12)


def test_nominal_zmp_stays_inside_the_support_polygon(nominal: walking.WalkResult) -> None:
    # the reference sits at the foot centre in single support: 70 mm (half the width) from the edge
    single = np.array([nominal.plan.phases[i].kind == "single" for i in nominal.phase])
    assert nominal.ref_margin[single].min() == pytest.approx(0.07, abs=1e-9)
    assert nominal.min_margin > 0.06
    assert np.all(nominal.margin > 0.0)
    assert np.abs(nominal.margin - nominal.ref_margin).max() <= nominal.max_tracking_error + 1e-12


def test_without_preview_the_zmp_leaves_the_support_polygon() -> None:
    # Kajita 2003's point: a servo that sees only the present reference (h = 0) starts moving
    # the CoM too late, and the ZMP overshoots out of the feet (negative margin)
    w = walking.generate_walk(walking.straight_walk(3), zc=ZC, preview=0.0)
    assert w.horizon == 0 and w.min_margin < -0.1


def test_a_bad_reference_leaves_the_polygon_with_a_negative_margin() -> None:
    plan = walking.straight_walk(2)
    pts = np.array([[0.0, 0.0], [0.0, 0.5]])
    np.testing.assert_allclose(plan.margin(pts, [0.0, 0.0]), [0.12, -(0.5 - 0.17)], atol=1e-12)


def test_result_is_frozen_and_read_only(nominal: walking.WalkResult) -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        nominal.zc = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        nominal.com[0, 0] = 1.0
    assert "max ZMP error" in repr(nominal)


def test_reused_controller_gives_the_same_walk_and_a_foreign_one_is_rejected(nominal: walking.WalkResult) -> None:
    again = walking.generate_walk(nominal.plan, zc=ZC, controller=nominal.controller)
    np.testing.assert_array_equal(again.com, nominal.com)
    other = walking.design_walk_controller(zc=ZC, dt=0.01)
    with pytest.raises(ValueError, match="designed for another model"):
        walking.generate_walk(nominal.plan, zc=ZC, controller=other)


def test_com_height_mismatch(nominal: walking.WalkResult) -> None:
    # the robot's CoM 10 % higher than the model's: the integral action still brings the
    # CoM to the final midpoint; the ZMP (of the real robot) tracks worse but stays inside
    w = walking.generate_walk(nominal.plan, zc=ZC, zc_true=1.1 * ZC)
    assert w.zc == ZC and w.zc_true == pytest.approx(1.1 * ZC)
    np.testing.assert_allclose(w.zmp, w.com - 1.1 * ZC / G * w.com_acc, atol=1e-12)
    assert nominal.max_tracking_error < w.max_tracking_error < 0.05
    assert w.min_margin > 0.0
    np.testing.assert_allclose(w.com[-1], nominal.plan.final_midpoint, atol=1e-3)


def test_h_infinity_preview(nominal: walking.WalkResult) -> None:
    w = walking.generate_walk(nominal.plan, zc=ZC, gamma=2.0)
    assert w.controller.gamma == 2.0 and w.controller.spectral_radius < 1.0
    assert w.max_tracking_error < 1e-2 and w.min_margin > 0.05
    np.testing.assert_allclose(w.com[-1], nominal.plan.final_midpoint, atol=1e-3)
    # the same walk as the LQ one to within a millimetre: gamma = 2 is far above the minimal
    # level (about 1.1 at h = 320), where the H-infinity design tends to the LQ one
    assert np.abs(w.com - nominal.com).max() < 1e-3


# -- the command line ----------------------------------------------------------------------
def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    header = path.read_text().splitlines()[0].split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1)


def test_cli_default_walk_writes_the_library_values(tmp_path: Path) -> None:
    result = CliRunner().invoke(walk, ["--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    header, data = read_csv(tmp_path / "out" / "walk.csv")
    assert tuple(header) == CSV_COLUMNS == ("t", "zmp_ref_x", "zmp_ref_y", "zmp_x", "zmp_y", "com_x", "com_y",
                                            "com_vx", "com_vy", "com_ax", "com_ay", "jerk_x", "jerk_y")
    ref = walking.generate_walk(walking.straight_walk(6), zc=ZC)
    assert len(ref.plan.footsteps) - 2 >= 6  # at least six steps
    expected = np.column_stack([ref.t, ref.zmp_ref, ref.zmp, ref.com, ref.com_vel, ref.com_acc, ref.jerk])
    np.testing.assert_allclose(data, expected, rtol=1e-10, atol=1e-12)
    # the columns are the cart-table's state and input: the exact integration of a held jerk
    # (Kajita et al. 2003, eq (6)) takes one row to the next, to the CSV's 12 digits
    dt, c, v, a, j = ref.dt, data[:, 5:7], data[:, 7:9], data[:, 9:11], data[:, 11:13]
    np.testing.assert_allclose(c[1:], c[:-1] + dt * v[:-1] + dt**2 / 2 * a[:-1] + dt**3 / 6 * j[:-1], atol=1e-9)
    np.testing.assert_allclose(v[1:], v[:-1] + dt * a[:-1] + dt**2 / 2 * j[:-1], atol=1e-9)
    np.testing.assert_allclose(a[1:], a[:-1] + dt * j[:-1], atol=1e-7)
    for name in ("walk_time.png", "walk_top.png"):
        assert (tmp_path / "out" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_example_config(tmp_path: Path) -> None:
    result = CliRunner().invoke(walk, [str(EXAMPLE), "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    _, data = read_csv(tmp_path / "walk.csv")
    timing = walking.StepTiming(single=0.8, double=0.2, initial=1.0, final=1.5)
    ref = walking.generate_walk(walking.straight_walk(8, stride=0.25, width=0.2, timing=timing), zc=ZC)
    np.testing.assert_allclose(data[:, 5:7], ref.com, atol=1e-11)


def test_cli_walk_alone_writes_to_results_walk(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(walk, [])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "results" / "walk" / "walk.csv").is_file()


def test_cli_explicit_footsteps(tmp_path: Path) -> None:
    cfg = tmp_path / "steps.toml"
    cfg.write_text(
        '[robot]\nzc = 0.7\n[controller]\ndt = 0.01\n[timing]\ntransfer = "linear"\n'
        '[[footsteps]]\nx = 0.0\ny = 0.1\nside = "left"\n'
        '[[footsteps]]\nx = 0.0\ny = -0.1\nside = "right"\n'
        '[[footsteps]]\nx = 0.2\ny = 0.12\nside = "left"\nyaw = 0.2\n'
        '[[footsteps]]\nx = 0.2\ny = -0.08\nside = "right"\nyaw = 0.2\n'
    )
    result = CliRunner().invoke(walk, [str(cfg), "--out", str(tmp_path / "o")])
    assert result.exit_code == 0, result.output
    _, data = read_csv(tmp_path / "o" / "walk.csv")
    steps = (walking.Footstep(0, 0.1, "left"), walking.Footstep(0, -0.1, "right"),
             walking.Footstep(0.2, 0.12, "left", yaw=0.2), walking.Footstep(0.2, -0.08, "right", yaw=0.2))
    ref = walking.generate_walk(walking.FootstepPlan(steps, transfer="linear"), zc=0.7, dt=0.01)
    np.testing.assert_allclose(data[:, 5:7], ref.com, atol=1e-11)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[robot]\nzcc = 0.8\n", "unknown key robot.zcc"),
        ("[robots]\nzc = 0.8\n", r"unknown table \[robots\]"),
        ('[robot]\nzc = "high"\n', "robot.zc must be a finite number"),
        ("[robot]\nzc = -0.8\n", "robot.zc must be a positive"),
        ("[controller]\nR = 0\n", "controller.R must be positive"),
        ('[controller]\nstart = "now"\n', "controller.start must be one of"),
        ("[timing]\ndouble = -0.2\n", "StepTiming.double must be a non-negative"),
        ("[walk]\nn_steps = 2.5\n", "walk.n_steps must be an integer"),
        ("[walk]\nwidth = 0.05\n", "overlap"),
        ('[walk]\nn_steps = 2\n[[footsteps]]\nx = 0\ny = 0\nside = "left"\n', "either a \\[walk\\] table or"),
        ('[[footsteps]]\nx = 0\nside = "left"\n', r"footsteps\[0\] needs the key y"),
        ('[[footsteps]]\nx = 0\ny = 0\nside = "left"\nheel = 1\n', r"unknown key footsteps\[0\].heel"),
        ("[robot\nzc = 0.8\n", "not valid TOML"),
    ],
)
def test_cli_config_errors_exit_2_naming_the_key(tmp_path: Path, text: str, match: str) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    result = CliRunner().invoke(walk, [str(cfg), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "Invalid value for CONFIG" in result.output and "bad.toml" in result.output
    assert re.search(match, result.output), result.output
    assert not (tmp_path / "o").exists()


def test_cli_infeasible_design_propagates_the_design_error(tmp_path: Path) -> None:
    cfg = tmp_path / "hinf.toml"
    cfg.write_text("[controller]\ndt = 0.04\ngamma = 0.3\n")
    result = CliRunner().invoke(walk, [str(cfg), "--out", str(tmp_path)])
    # below the minimal gamma the design does not exist; the main CLI maps this to exit code 1
    assert isinstance(result.exception, pc.InfeasibleGammaError)
    assert isinstance(result.exception, pc.DesignError)
    assert "minimal feasible gamma" in str(result.exception)


def test_parse_config_defaults() -> None:
    cfg = parse_config({})
    assert (cfg.zc, cfg.dt, cfg.preview, cfg.Q, cfg.R, cfg.gamma) == (0.814, 0.005, 1.6, 1.0, 1e-6, None)
    assert len(cfg.plan.footsteps) == 8
    with pytest.raises(ConfigError, match=r"unknown key controller\.horizon"):
        parse_config({"controller": {"horizon": 320}})


# -- the benchmark script --------------------------------------------------------------------
def test_bench_walking_quick() -> None:
    out = run_script(BENCH / "bench_walking.py", "--quick")
    assert "design, h = 3000" in out and "10 s walk" in out


def test_walking_figures_behave_like_matplotlib(tmp_path: Path) -> None:
    import matplotlib.pyplot as plt

    w = walking.generate_walk(walking.straight_walk(2), zc=ZC)
    before = plt.get_fignums()
    walking.save_figures(w, tmp_path)  # files only: no pyplot figure left open
    assert plt.get_fignums() == before
    fig = walking.plot_timeseries(w)  # no fig=: pyplot's, so plt.show() shows it
    assert fig.number in plt.get_fignums()
    mine, ax = plt.subplots()
    assert walking.plot_top_view(w, ax=ax) is mine and ax.get_aspect() == 1.0
    # the legends sit above the panels (time series), outside the data
    fig.canvas.draw()
    top = fig.axes[0]
    assert top.get_legend().get_window_extent().y0 >= top.get_window_extent().y1 - 1
