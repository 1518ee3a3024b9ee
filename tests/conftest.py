"""Shared fixtures and helpers for the previewctl tests."""

from __future__ import annotations

import pytest

import previewctl as pc


@pytest.fixture
def servo() -> pc.DiscreteSystem:
    """The servomechanism of the paper's section 4.1."""
    return pc.models.servomechanism()


@pytest.fixture(autouse=True)
def _close_pyplot_figures():
    """Figures made without a path are pyplot's (previewctl.plots): close them after every test."""
    yield
    if "matplotlib.pyplot" in __import__("sys").modules:
        import matplotlib.pyplot as plt

        plt.close("all")
