"""Packaging metadata: the license pyproject declares is a file that ships with the project."""

import pathlib
import tomllib

ROOT = pathlib.Path(__file__).parents[1]


def test_declared_license_file_exists_and_is_the_mit_text():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    project = pyproject["project"]
    assert project["license"] == "MIT"
    # license-files (PEP 639) needs setuptools >= 77 to be copied into the wheel and sdist.
    assert "setuptools>=77" in pyproject["build-system"]["requires"]
    files = sorted(p for pattern in project.get("license-files", []) for p in ROOT.glob(pattern))
    assert [p.name for p in files] == ["LICENSE"]
    assert files[0].read_text().splitlines()[:3] == [
        "MIT License",
        "",
        "Copyright (c) 2026 the jaxsimp authors",
    ]
