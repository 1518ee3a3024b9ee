"""The kernel choice is a function of the call and of numba's cache files (issue 23, item 4).

``simulate(..., kernel="auto" | "numpy" | "numba")``: the route depends on the option, the run's
length, the law's size, whether numba is installed and, in one band of lengths, whether numba's
on-disk cache holds the compiled adaptive loop; never on what the process ran before. The
decisions are checked, not timed: the rule's closed form (:mod:`previewctl.adaptive.kernels.tiering`),
the same decisions before and after a long plain loop and a compiled run in this process, the
same decisions in a fresh interpreter with the same cache and the cold rule with an empty one; the
routes give the plain loop's numbers (second route: ``fast=False``) and a campaign's rows do not
depend on the route.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _campaign import servo as servo_campaign

import previewctl as pc
from previewctl.adaptive.kernels import loop, tiering
from previewctl.campaign import parse_campaign
from previewctl.simulation import kernels

# the numba kernels compile (cold: about a minute) in one xdist worker, once per run; the
# other tests of the group load them from numba's cache (pyproject: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("numba")

SERVO = pc.models.servomechanism()
APC = pc.design_apc(SERVO, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.125)
#: (kernel, steps, regressor size) calls whose decisions are compared across process histories
CALLS = [(k, n, nz) for k in ("auto", "numpy", "numba") for n in (100, 6000, 40_000, 245_530, 245_531, 10**7)
         for nz in (13, 650)]


def closed_form(kernel: str, n: int, nz: int, cached: bool) -> bool:
    """The rule, written out: T = N (40 + 0.15 nz) us; compiled from 10.3 s, or from 1.5 s when cached."""
    if kernel != "auto":
        return kernel == "numba"
    plain = n * (40e-6 + 0.15e-6 * nz)
    return plain >= 10.3 or (plain >= 1.5 and cached)


def decisions() -> list[bool]:
    return [tiering.adaptive_compiled(k, n, nz) for k, n, nz in CALLS] + [
        tiering.self_tuning_compiled(k, n) for k, n, _ in CALLS]


def compiled_runs(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Counts the runs of the compiled adaptive loop (the kind's kernel imports adaptive_trace on use)."""
    seen: list[int] = []
    real = loop.adaptive_trace

    def spy(*args: Any, **kw: Any) -> Any:
        seen.append(1)
        return real(*args, **kw)

    monkeypatch.setattr(loop, "adaptive_trace", spy)
    return seen


def test_the_rule_in_closed_form(monkeypatch: pytest.MonkeyPatch) -> None:
    # a cold cache: auto: N (40 + 0.15 nz) us >= 0.3 + 10 s, i.e. N >= 10.3 / 41.95e-6 = 245530.4 for nz = 13
    monkeypatch.setattr(tiering, "numba_installed", lambda: True)
    monkeypatch.setattr(tiering, "adaptive_cached", lambda: False)
    assert not tiering.adaptive_compiled("auto", 245_530, 13)
    assert tiering.adaptive_compiled("auto", 245_531, 13)
    # nz = 650 (the cart-table at h = 320): 10.3 / (40e-6 + 97.5e-6) = 74909.1
    assert not tiering.adaptive_compiled("auto", 74_909, 650) and tiering.adaptive_compiled("auto", 74_910, 650)
    # self-tuning: N 20 us >= 60 s, N >= 3e6
    assert not tiering.self_tuning_compiled("auto", 2_999_999) and tiering.self_tuning_compiled("auto", 3_000_000)
    assert tiering.adaptive_compiled("numba", 1, 13) and not tiering.adaptive_compiled("numpy", 10**9, 13)
    # the band where numba's cache is asked: from 1.5 s of plain loop, N >= 1.5 / 41.95e-6 = 35756.9
    asked: list[int] = []
    for cached in (False, True):
        asked.clear()
        monkeypatch.setattr(tiering, "adaptive_cached", lambda c=cached: asked.append(1) or c)
        assert not tiering.adaptive_compiled("auto", 35_756, 13) and not asked  # below the band: not asked
        assert tiering.adaptive_compiled("auto", 35_757, 13) is cached
        # nz = 650: 1.5 / 137.5e-6 = 10909.1
        assert not tiering.adaptive_compiled("auto", 10_909, 650)
        assert tiering.adaptive_compiled("auto", 10_910, 650) is cached
        assert tiering.adaptive_compiled("auto", 245_531, 13)  # a cold compilation pays: cached or not
        assert not tiering.adaptive_compiled("numpy", 10**6, 13) and tiering.adaptive_compiled("numba", 1, 13)
        for k, n, nz in CALLS:
            assert tiering.adaptive_compiled(k, n, nz) is closed_form(k, n, nz, cached), (k, n, nz, cached)
    monkeypatch.setattr(tiering, "numba_installed", lambda: False)
    asked.clear()
    assert not tiering.adaptive_compiled("auto", 10**9, 13) and not tiering.self_tuning_compiled("auto", 10**9)
    assert not tiering.adaptive_compiled("auto", 40_000, 13) and not asked


def test_the_same_call_takes_the_same_route_whatever_ran_before(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    pytest.importorskip("numba")
    # numba's cache holds the loop (compiled into it here if it did not): the band's answer is "cached"
    assert tiering.compile_now(self_tuning=False)
    assert tiering.adaptive_cached()
    seen = compiled_runs(monkeypatch)
    before = decisions()
    assert before[: len(CALLS)] == [closed_form(k, n, nz, True) for k, n, nz in CALLS]
    r = np.sign(np.sin(np.arange(6000) * 2 * np.pi / 200))
    pc.simulate(SERVO, APC, r)  # auto, 6000 samples: the plain loop
    assert seen == []
    # a long plain loop (the former policy counted it towards a cold compilation), then the
    # compiled kernel in this process (the former policy then took it for any run)
    pc.simulate(SERVO, APC, np.tile(r, 2))
    assert seen == []
    for _ in range(300):  # what the former counter would have summed to 60 s of plain loop
        tiering.adaptive_compiled("auto", 200_000, 13)
    pc.simulate(SERVO, APC, r[:300], kernel="numba")
    assert seen == [1]
    assert decisions() == before
    pc.simulate(SERVO, APC, r)  # the same call as the first: the plain loop again
    assert seen == [1]
    # and a fresh interpreter decides the same
    code = (
        "from previewctl.adaptive.kernels import tiering as t\n"
        f"C = {CALLS!r}\n"
        "print([t.adaptive_compiled(k, n, z) for k, n, z in C] + [t.self_tuning_compiled(k, n) for k, n, _ in C])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str(before)
    # with an empty cache the band takes the plain loop (the cold rule), the rest decides the same
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr
    cold = [closed_form(k, n, nz, False) for k, n, nz in CALLS] + before[len(CALLS):]
    assert out.stdout.strip() == str(cold) != str(before)
    # in this process (the cache warm), an "auto" run in the band takes the compiled loop
    pc.simulate(SERVO, APC, np.ones(40_000))
    assert seen == [1, 1]


def test_the_explicit_option_and_its_check(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("numba")
    seen = compiled_runs(monkeypatch)
    true = SERVO.with_matrices(B=0.8 * SERVO.B)
    r = np.sign(np.sin(np.arange(400) * 2 * np.pi / 200))
    slow = pc.simulate(true, APC, r, fast=False)  # second route: the plain runtime loop
    fast = pc.simulate(true, APC, r, kernel="numba")
    assert seen == [1]
    np.testing.assert_allclose(fast.u, slow.u, rtol=0, atol=1e-12 * np.abs(slow.u).max())
    np.testing.assert_allclose(fast.gains, slow.gains, rtol=0, atol=1e-12 * np.abs(slow.gains).max())
    plain = pc.simulate(true, APC, r, kernel="numpy")
    assert seen == [1]
    np.testing.assert_array_equal(plain.u, slow.u)
    pc.simulate(true, APC, r, kernel="numba", fast=False)  # fast=False: the plain loop, whatever kernel says
    assert seen == [1]
    with pytest.raises(ValueError, match=r"kernel must be one of \('auto', 'numba', 'numpy'\), got 'numbaa' "
                                         r"\(did you mean 'numba'\?\)"):
        pc.simulate(true, APC, r, kernel="numbaa")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="kernel must be one of"):
        pc.simulate(true, pc.design_preview(SERVO, Q=20, R=1, horizon=7), r, kernel=None)  # type: ignore[arg-type]
    monkeypatch.setattr(kernels, "numba_installed", lambda: False)
    with pytest.raises(ImportError, match=r"kernel='numba' needs numba: pip install 'previewctl\[fast\]'"):
        pc.simulate(true, APC, r, kernel="numba")


def test_a_kinds_kernel_hook_of_three_arguments_still_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    # a kind written for the former hook kernel(rt, plant, sig): called without the choice
    import dataclasses

    from previewctl import kinds
    from previewctl.simulation.kernels import plain_loop

    seen: list[str] = []

    def old_hook(rt: Any, plant: Any, sig: Any) -> Any:
        seen.append("old")
        return lambda bound: plain_loop(plant, rt, sig, bound)

    def new_hook(rt: Any, plant: Any, sig: Any, choice: Any) -> Any:
        seen.append(choice)
        return None

    preview = kinds.get("preview")
    ctrl = pc.design_preview(SERVO, Q=20, R=1, horizon=7)
    ref = pc.simulate(SERVO, ctrl, np.ones(50), fast=False)
    for hook in (old_hook, new_hook):
        kind = dataclasses.replace(preview, kernel=hook)
        monkeypatch.setattr(kernels, "kind_of", lambda obj, k=kind: k)
        res = pc.simulate(SERVO, ctrl, np.ones(50), kernel="numpy")
        np.testing.assert_array_equal(res.u, ref.u)  # both run the plain loop
    assert seen == ["old", "numpy"]


def test_a_campaigns_rows_do_not_depend_on_the_route(monkeypatch: pytest.MonkeyPatch) -> None:
    # an APC and an MRAC campaign case by case with every case forced on the compiled loop, then on
    # the plain one, and batched (the campaigns' default route, adaptive.kernels.batch): one set of rows
    pytest.importorskip("numba")
    import pyarrow as pa

    from previewctl.campaign import make_plan
    from previewctl.campaign.evaluate import run_cases
    from previewctl.campaign.execute import plan_tasks

    raw = servo_campaign(campaign={"samples": 3}, design=[
        {"name": "apc", "kind": "apc", "Q": 20, "R": 1, "horizon": 7, "Gamma": 0.01},
        {"name": "mrac", "kind": "mrac", "Q": 20, "R": 1, "Gamma": 0.5},
    ])
    plan, params = make_plan(parse_campaign(raw))
    tasks = plan_tasks(plan, np.arange(plan.cases, dtype=np.int64), None)

    def rows(one_by_one: bool) -> list[dict[str, Any]]:
        return pa.concat_tables([run_cases(plan, ids, params[ids % plan.variants], one_by_one=one_by_one)
                                 for ids in tasks]).to_pylist()

    seen = compiled_runs(monkeypatch)
    tables = {}
    for forced in (True, False):
        monkeypatch.setattr(tiering, "adaptive_compiled", lambda *a, forced=forced: forced)
        tables[forced] = rows(one_by_one=True)
    assert len(seen) == 6  # every case of the first pass, none of the second
    tables["batched"] = rows(one_by_one=False)
    assert len(seen) == 6  # the batched route runs no single-run kernel
    for other in (False, "batched"):
        for a, b in zip(tables[True], tables[other], strict=True):
            assert a.keys() == b.keys()
            for key, x in a.items():
                if isinstance(x, float):
                    assert x == pytest.approx(b[key], rel=1e-9, abs=1e-12, nan_ok=True), (other, a["case_id"], key)
                else:
                    assert x == b[key], (other, a["case_id"], key)


def test_a_cold_first_call_of_a_medium_run_imports_no_numba(tmp_path: Path) -> None:
    pytest.importorskip("numba")
    code = (
        "import sys, numpy as np, previewctl as pc\n"
        "s = pc.models.servomechanism()\n"
        "d = pc.design_apc(s, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.01)\n"
        "fast = pc.simulate(s, d, np.ones(6000))\n"
        "slow = pc.simulate(s, d, np.ones(6000), fast=False)\n"
        "assert np.array_equal(fast.u, slow.u)\n"
        "print('numba' in sys.modules)\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
