"""What a package ships besides code: the licence, the typing marker, the changelog, ``--version``."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

from click.testing import CliRunner

import previewctl as pc
from previewctl.cli import cli

ROOT = Path(__file__).resolve().parent.parent


def test_license_file_is_the_declared_one() -> None:
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert meta["license"] == {"text": "BSD-3-Clause"}
    assert (ROOT / "LICENSE").read_text().startswith("BSD 3-Clause License")


def test_typed_marker_is_in_the_package() -> None:
    assert resources.files("previewctl").joinpath("py.typed").is_file()


def test_no_extra_claims_an_optional_core_dependency() -> None:
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = {d.split(">")[0].split("=")[0] for d in meta["dependencies"]}
    for extra, deps in meta["optional-dependencies"].items():
        if extra in ("test", "dev"):
            continue
        assert not core & {d.split(">")[0].split("=")[0] for d in deps}, extra


def test_version_option_and_changelog() -> None:
    result = CliRunner().invoke(cli, ["--version"])
    assert result.exit_code == 0 and pc.__version__ in result.output
    assert (ROOT / "CHANGELOG.md").read_text().startswith("# Changelog")
