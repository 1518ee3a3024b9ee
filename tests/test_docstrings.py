"""The numpydoc sections of the public API (issue 12: every public function with Parameters, Returns and
Examples; the examples run as doctests),
and the one description of the models the design entries accept, checked against what they do accept.

The sections are read from the headings (a title line over a line of dashes, numpydoc's layout), so the
test needs no numpydoc install; the Sphinx site (tests/test_docs_site.py) renders the same docstrings.
"""

from __future__ import annotations

import importlib
import inspect
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import control as ct
import numpy as np
import pytest
import scipy.signal as signal

import previewctl as pc

#: the public modules: the package, the subpackages of its ``__all__`` and the documented interop module
MODULES = ("previewctl", "previewctl.adaptive", "previewctl.constrained", "previewctl.models", "previewctl.plots",
           "previewctl.runtime", "previewctl.simulation", "previewctl.walking", "previewctl.interop",
           "previewctl.kinds", "previewctl.estimator")

#: the words every entry that takes a design model uses for it (one phrase, the same everywhere)
PHRASE = ("a discrete-time python-control ``StateSpace`` or ``TransferFunction`` or scipy.signal ``dlti`` "
          "(``StateSpace``, ``TransferFunction``, ``ZerosPolesGain``) with a numeric ``dt``")


def sections(doc: str | None) -> set[str]:
    lines = (doc or "").splitlines()
    return {lines[i].strip() for i in range(len(lines) - 1)
            if lines[i].strip() and re.fullmatch(r"\s*-{3,}\s*", lines[i + 1])}


def public_functions() -> Iterator[tuple[str, Callable[..., Any]]]:
    seen: set[int] = set()
    names = [(m, n) for m in MODULES for n in importlib.import_module(m).__all__]
    names += [("previewctl", n) for n in pc._LAZY]
    for module, name in names:
        obj = getattr(importlib.import_module(module), name)
        if inspect.isfunction(obj) and id(obj) not in seen:
            seen.add(id(obj))
            yield f"{module}.{name}", obj


FUNCTIONS = dict(public_functions())


def test_the_public_api_is_found() -> None:
    # a guard against a collector that finds nothing (the functions the issue named among them)
    found = set(FUNCTIONS.values())
    assert {pc.design_preview, pc.check_assumptions, pc.simulate_batch, pc.models.servomechanism,
            pc.walking.preview_horizon, pc.interop.as_system} <= found
    assert len(found) > 40


@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_every_public_function_has_parameters_returns_and_examples(name: str) -> None:
    func = FUNCTIONS[name]
    found = sections(inspect.getdoc(func))
    if inspect.signature(func).parameters:
        assert "Parameters" in found, f"{name}: no Parameters section"
    assert found & {"Returns", "Yields"}, f"{name}: no Returns section"
    assert "Examples" in found, f"{name}: no Examples section"


def test_sections_reads_numpydoc_headings() -> None:
    assert sections("Title.\n\nParameters\n----------\nx : int\n\nReturns\n-------\nint\n") == {
        "Parameters", "Returns"}
    assert sections("Parameters are those of design_preview.\n") == set()


ENTRIES: dict[str, Callable[..., Any]] = {
    "design_preview": lambda s: pc.design_preview(s, Q=1, R=1, horizon=3),
    "design_apc": lambda s: pc.design_apc(s, Q=1, R=1, horizon=3, Gamma=0.01),
    "design_mrac": lambda s: pc.design_mrac(s, Q=1, R=1, Gamma=0.01),
    "design_self_tuning": lambda s: pc.design_self_tuning(s, Q=1, R=1, horizon=3),
    "minimal_gamma": lambda s: pc.minimal_gamma(s, Q=1, R=1, horizon=3),
    "check_assumptions": lambda s: pc.check_assumptions(s, Q=1, R=1, horizon=3),
    "closed_loop": lambda s: pc.design_preview(pc.DiscreteSystem([[0.5]], [[1.0]], [[1.0]], dt=0.1),
                                               Q=1, R=1, horizon=3).closed_loop(s),
    "design_kalman": lambda s: pc.design_kalman(s, W=1, V=1),
    "with_disturbance_states": lambda s: pc.estimator.with_disturbance_states(s),
}
DOCS = {"design_preview": pc.design_preview, "design_apc": pc.design_apc, "design_mrac": pc.design_mrac,
        "design_self_tuning": pc.design_self_tuning, "minimal_gamma": pc.minimal_gamma,
        "check_assumptions": pc.check_assumptions,
        "closed_loop": pc.PreviewController.closed_loop, "design_kalman": pc.design_kalman,
        "with_disturbance_states": pc.estimator.with_disturbance_states}


@pytest.mark.parametrize("name", sorted(ENTRIES))
def test_the_entries_say_what_they_accept_and_accept_it(name: str) -> None:
    doc = " ".join((inspect.getdoc(DOCS[name]) or "").split())
    assert PHRASE in doc, f"{name}: the system parameter does not use the shared phrase"
    assert "interop.as_system" in doc
    # what the phrase says: a discrete python-control TransferFunction and StateSpace, a scipy dlti ...
    for model in (ct.tf([1.0], [1.0, -0.5], 0.1), ct.ss([[0.5]], [[1.0]], [[1.0]], 0, 0.1),
                  signal.dlti([1.0], [1.0, -0.5], dt=0.1), signal.dlti([], [0.5], 1.0, dt=0.1)):
        ENTRIES[name](model)
    # ... and a continuous one (or dt=True) raises ShapeError saying how to sample it
    with pytest.raises(pc.ShapeError, match=r"dt="):
        ENTRIES[name](ct.tf([1.0], [1.0, 1.0]))
    with pytest.raises(pc.ShapeError, match=r"dt=True"):
        ENTRIES[name](ct.tf([1.0], [1.0, -0.5], True))


def test_simulate_says_how_it_samples_a_continuous_plant() -> None:
    doc = " ".join((inspect.getdoc(pc.simulate) or "").split())
    assert "a continuous one sampled with a zero-order hold at the controller's ``dt``" in doc
    ctrl = pc.design_preview(pc.DiscreteSystem.from_control(ct.tf([1.0], [1.0, 1.0]), dt=0.1), Q=1, R=1,
                             horizon=3)
    sampled = pc.DiscreteSystem.from_control(ct.tf([1.0], [1.0, 1.0]), dt=0.1)
    # the continuous plant at the controller's dt is the zero-order-hold model (from_control's route)
    a = pc.simulate(ct.tf([1.0], [1.0, 1.0]), ctrl, np.ones(20), start="rest")
    b = pc.simulate(sampled, ctrl, np.ones(20), start="rest")
    np.testing.assert_allclose(a.y, b.y, rtol=0, atol=1e-14)


def test_the_shared_fragment_is_filled_in_at_the_docstring_s_indentation() -> None:
    from previewctl._docs import ACCEPTED_MODELS, accepts_models

    def f() -> None:
        """Title.

        Parameters
        ----------
        system : model
            The model:
            {accepted models}
        """

    doc = inspect.getdoc(accepts_models(f)) or ""
    assert "{accepted models}" not in doc and " ".join(doc.split()).endswith(" ".join(ACCEPTED_MODELS.split()))
    assert all(line.startswith("    ") for line in doc.split("The model:\n")[1].splitlines())
    with pytest.raises(ValueError, match=r"no '\{accepted models\}' line"):
        accepts_models(lambda: None)


def test_the_modules_left_out_of_the_doctest_run_have_no_doctests() -> None:
    # pyproject's --ignore-glob keeps the doctest collection from importing the modules that compile
    # numba kernels on import; a doctest written in one of them would never run
    import fnmatch
    import tomllib

    root = Path(__file__).resolve().parent.parent
    addopts = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]["addopts"]
    globs = [opt.split("=", 1)[1] for opt in addopts.split() if opt.startswith("--ignore-glob=")]
    left_out = [p for p in (root / "src" / "previewctl").rglob("*.py") if any(fnmatch.fnmatch(str(p), g) for g in globs)]
    assert len(left_out) >= 6  # _numba and the compiled twins of the design, adaptive, constrained and batch code
    for path in left_out:
        assert ">>>" not in path.read_text(encoding="utf-8"), path
    # and they are the ones that import numba (previewctl._numba) when imported
    for path in left_out:
        text = path.read_text(encoding="utf-8")
        assert path.name == "_numba.py" or "_numba import" in text or "import _numba" in text, path
