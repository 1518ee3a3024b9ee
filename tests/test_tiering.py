"""The compiled adaptive kernel is used only when it pays (issue 14, item 2).

The decisions are checked, not timed: a cold first call of a medium run takes the plain loop and
does not even import numba; a long run, a warm process or a run after enough plain-loop time takes
the compiled one. The cache index path is checked against numba's own (a second route).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import previewctl as pc
from previewctl.adaptive.kernels import tiering

# the numba kernels compile (cold: about a minute) in one xdist worker, once per run; the
# other tests of the group load them from numba's cache (pyproject: --dist loadgroup)
pytestmark = pytest.mark.xdist_group("numba")


def test_costs_and_the_cold_decision(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(tiering, "_numba_available", lambda: True)
    monkeypatch.setattr(tiering, "_compiled_in_process", lambda: False)
    monkeypatch.setattr(tiering, "_cached_on_disk", lambda: False)
    monkeypatch.setattr(tiering, "_spent", 0.0)
    plain, compiled = tiering.estimated_costs(5000, 13)
    # closed forms of the module's model: N (base + per-entry nz) and N step + import + compile
    assert plain == pytest.approx(5000 * (40e-6 + 13 * 0.15e-6))
    assert compiled >= tiering.COMPILE_SECONDS
    assert not tiering.use_compiled(5000, 13)  # 0.2 s of plain loop against 10 s of compilation
    assert tiering.use_compiled(1_000_000, 13)  # 42 s against 10.8 s
    # many medium runs pay for the compilation together
    runs = 0
    while not tiering.use_compiled(20_000, 13):
        runs += 1
    assert runs == int(tiering.COMPILE_SECONDS // (20_000 * (40e-6 + 13 * 0.15e-6)))


def test_the_warm_decisions(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(tiering, "_numba_available", lambda: True)
    monkeypatch.setattr(tiering, "_spent", 0.0)
    monkeypatch.setattr(tiering, "_compiled_in_process", lambda: False)
    monkeypatch.setattr(tiering, "_cached_on_disk", lambda: True)
    assert tiering.use_compiled(20_000, 13)  # 0.8 s plain against 0.56 s import + load + run
    monkeypatch.setattr(tiering, "_compiled_in_process", lambda: True)
    assert tiering.use_compiled(100, 13)
    monkeypatch.setattr(tiering, "_numba_available", lambda: False)
    assert not tiering.use_compiled(10**7, 13)


def test_the_cache_index_path_is_numbas_own(tmp_path: Path) -> None:
    # second route: numba's own locator, in this process and in one with NUMBA_CACHE_DIR set
    pytest.importorskip("numba")
    from previewctl.adaptive.kernels import _compiled as _adaptive_compiled

    index = _adaptive_compiled.loop._cache._cache_file._index_path
    assert str(index) in {str(tiering.index_path(d)) for d in tiering._cache_dirs()}
    tiering.compile_now(self_tuning=False)
    assert os.path.exists(index) and tiering._cached_on_disk()
    # with NUMBA_CACHE_DIR set: numba's path is ours, and an empty cache folder is seen as empty
    # (no compilation there: a cold one costs a minute of CPU, and the in-process compile_now
    # above already checked that a cache numba wrote is seen)
    code = (
        "from previewctl.adaptive.kernels import _compiled as c, tiering as t\n"
        "print(c.loop._cache._cache_file._index_path == str(t.index_path(t._cache_dirs()[0])))\n"
        "print(t._cached_on_disk())\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "False"]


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


def test_long_runs_still_agree_with_the_plain_loop() -> None:
    # whichever route the policy takes, the numbers are the plain loop's (to round-off)
    pytest.importorskip("numba")
    tiering.compile_now(self_tuning=False)
    servo = pc.models.servomechanism()
    apc = pc.design_apc(servo, Q=20, R=1, horizon=7, gamma=27.36, Gamma=0.125)
    r = np.sign(np.sin(np.arange(6000) * 2 * np.pi / 200))
    fast = pc.simulate(servo.with_matrices(B=0.8 * servo.B), apc, r)
    slow = pc.simulate(servo.with_matrices(B=0.8 * servo.B), apc, r, fast=False)
    np.testing.assert_allclose(fast.u, slow.u, rtol=0, atol=1e-12 * np.abs(slow.u).max())
