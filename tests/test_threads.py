"""Layer 3: small dense work on one BLAS thread (previewctl.design.threads).

The expected thread counts are read back from the BLAS libraries themselves
(threadpoolctl's ``threadpool_info``), a second route to the setting the module makes.
"""

from __future__ import annotations

import pytest
from threadpoolctl import threadpool_info, threadpool_limits

import previewctl as pc
from previewctl.design import structured, threads
from previewctl.design.threads import configure_small_blas, small_blas


def blas_threads() -> list[int]:
    return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]


@pytest.fixture
def two_threads() -> object:
    # raise the BLAS threads to 2 (CI sets OPENBLAS_NUM_THREADS=1) so that a limit is visible
    with threadpool_limits(limits=2, user_api="blas"):
        if not blas_threads() or max(blas_threads()) < 2:
            pytest.skip("this BLAS cannot run 2 threads here")
        yield


@pytest.fixture(autouse=True)
def default_config() -> object:
    previous = configure_small_blas()
    yield
    configure_small_blas(previous.threads, previous.max_order)


def test_small_work_runs_on_one_thread_and_the_setting_is_restored(two_threads: object) -> None:
    with small_blas(5):
        assert max(blas_threads()) == 1
        with small_blas(10):  # nested: still limited, and the outer block restores
            assert max(blas_threads()) == 1
        assert max(blas_threads()) == 1
    assert max(blas_threads()) == 2


def test_large_work_keeps_the_default_threads(two_threads: object) -> None:
    with small_blas(301):
        assert max(blas_threads()) == 2
    configure_small_blas(threads=1, max_order=1000)
    with small_blas(301):
        assert max(blas_threads()) == 1


def test_the_limit_can_be_switched_off_or_raised(two_threads: object) -> None:
    configure_small_blas(threads=None)
    with small_blas(5):
        assert max(blas_threads()) == 2
    configure_small_blas(threads=0)  # 0 means no limit, as in the environment variable
    with small_blas(5):
        assert max(blas_threads()) == 2


def test_restored_after_an_error(two_threads: object) -> None:
    with pytest.raises(RuntimeError), small_blas(5):
        raise RuntimeError("boom")
    assert max(blas_threads()) == 2


def test_design_runs_its_small_kernels_under_the_limit(two_threads: object, monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[int] = []
    orig = structured.solve_dare

    def spy(*a: object, **k: object) -> object:
        seen.append(max(blas_threads()))
        return orig(*a, **k)  # type: ignore[arg-type]

    monkeypatch.setattr(structured, "solve_dare", spy)
    servo = pc.models.servomechanism()
    pc.design_preview(servo, Q=20, R=1, horizon=7)
    pc.design_preview(servo, Q=20, R=1, horizon=7, gamma=27.36)
    pc.minimal_gamma(servo, Q=20, R=1, horizon=7, rtol=1e-3)
    assert seen and set(seen) == {1}
    assert max(blas_threads()) == 2


@pytest.mark.parametrize(
    ("name", "value", "match"),
    [
        ("PREVIEWCTL_SMALL_BLAS_THREADS", "two", r"PREVIEWCTL_SMALL_BLAS_THREADS must be a positive integer or 'off', got 'two'"),
        ("PREVIEWCTL_SMALL_BLAS_THREADS", "-1", r"got '-1'"),
        ("PREVIEWCTL_SMALL_BLAS_ORDER", "big", r"PREVIEWCTL_SMALL_BLAS_ORDER must be a non-negative integer, got 'big'"),
    ],
)
def test_bad_environment_values_are_named(monkeypatch: pytest.MonkeyPatch, name: str, value: str, match: str) -> None:
    monkeypatch.setenv(name, value)
    monkeypatch.setattr(threads, "_config", None)
    with pytest.raises(ValueError, match=match):
        threads.small_blas_config()


def test_environment_values_are_read(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PREVIEWCTL_SMALL_BLAS_THREADS", "off")
    monkeypatch.setenv("PREVIEWCTL_SMALL_BLAS_ORDER", "50")
    monkeypatch.setattr(threads, "_config", None)
    assert threads.small_blas_config() == threads.SmallBlasConfig(threads=None, max_order=50)
    monkeypatch.setenv("PREVIEWCTL_SMALL_BLAS_THREADS", "2")
    monkeypatch.setattr(threads, "_config", None)
    assert threads.small_blas_config().threads == 2


@pytest.mark.parametrize(("kw", "match"), [({"threads": -1}, "threads must be"), ({"max_order": 2.5}, "max_order must be")])
def test_bad_configuration_is_named(kw: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        configure_small_blas(**kw)
