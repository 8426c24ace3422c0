"""The wheel's package list in pyproject.toml covers every package of the source tree."""

from __future__ import annotations

import tomllib
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


def _setuptools() -> dict:
    return tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def test_every_atls_subpackage_ships_in_the_wheel() -> None:
    # a subpackage missing from the list is left out of a non-editable install, which an
    # editable install (the test environment) never notices
    listed = set(_setuptools()["packages"])
    found = {
        ".".join(init.parent.relative_to(REPO_ROOT).parts)
        for init in (REPO_ROOT / "atls").rglob("__init__.py")
        if "__pycache__" not in init.parts
    }
    assert found <= listed, f"not in [tool.setuptools] packages: {sorted(found - listed)}"


def test_every_listed_package_exists() -> None:
    settings = _setuptools()
    dirs = settings.get("package-dir", {})
    for name in settings["packages"]:
        folder = REPO_ROOT / dirs.get(name, name.replace(".", "/"))
        assert (folder / "__init__.py").is_file(), f"{name}: no {folder / '__init__.py'}"


def test_every_extension_is_named_after_its_source() -> None:
    # atls/core/_cfilter.c builds atls.core._cfilter, inside a listed package: a stale name would
    # build a module that atls.core.compiled never imports (and the Python fall-back would run)
    settings = _setuptools()
    exts = {e["name"]: e["sources"] for e in settings["ext-modules"]}
    assert sorted(exts) == ["atls.core._cfilter", "atls.core._cfilter3", "atls.sim._ccycle", "atls.sim._cplant"]
    for name, sources in exts.items():
        assert sources == [name.replace(".", "/") + ".c"]
        assert (REPO_ROOT / sources[0]).is_file(), sources[0]
        assert name.rpartition(".")[0] in settings["packages"]
