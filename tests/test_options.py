"""The enumerated options: one alias each (previewctl.options), one checker."""

from __future__ import annotations

from typing import get_args

import pytest

import previewctl as pc
from previewctl import options
from previewctl.options import Form, check_option, choices


def test_check_option_returns_the_value() -> None:
    assert check_option("form", "plain", Form) == "plain"


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ("integrale", r"form must be one of \('plain', 'integral'\), got 'integrale' \(did you mean 'integral'\?\)$"),
        ("zzz", r"form must be one of \('plain', 'integral'\), got 'zzz'$"),
        (3, r"form must be one of \('plain', 'integral'\), got 3$"),
        (["plain"], r"got \['plain'\]$"),
    ],
)
def test_check_option_names_the_choices(value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        check_option("form", value, Form)


def test_every_alias_lists_strings() -> None:
    aliases = [getattr(options, n) for n in options.__all__ if n[0].isupper()]
    assert len(aliases) >= 15
    for alias in aliases:
        assert choices(alias) == get_args(alias) and all(isinstance(v, str) for v in choices(alias))


def test_choices_refuses_what_is_no_option() -> None:
    with pytest.raises(TypeError, match="not an option alias"):
        choices(str)


def test_public_tuples_come_from_the_aliases() -> None:
    from previewctl.adaptive.kernels.loop import BACKENDS
    from previewctl.adaptive.laws import LAWS
    from previewctl.experiments.adaptation import DESIGNS, FAMILIES
    from previewctl.walking.footsteps import SIDES, TRANSFERS
    from previewctl.walking.generator import STARTS

    assert get_args(options.Variant) == pc.models.HELICOPTER_VARIANTS
    assert get_args(options.Law) == LAWS
    assert get_args(options.Backend) == BACKENDS
    assert get_args(options.DesignName) == DESIGNS
    assert get_args(options.Family) == FAMILIES
    assert get_args(options.Side) == SIDES
    assert get_args(options.Transfer) == TRANSFERS
    assert get_args(options.Start) == STARTS


def test_a_design_option_says_what_was_meant() -> None:
    with pytest.raises(ValueError, match=r"method must be one of .*\(did you mean 'augmented'\?\)"):
        pc.design_preview(pc.models.servomechanism(), Q=1, R=1, horizon=2, method="augmentd")  # type: ignore[arg-type]
