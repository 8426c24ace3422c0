"""The package's data: built-in experiments and robot models, read through ``importlib.resources``.

``models/`` and ``experiments/`` sit at the top of the repository and ship
inside the package as ``atls.models`` and ``atls.experiments``, so an installed
wheel finds them wherever it runs (a Ray worker on another machine included),
never through the source tree.  A built-in is named by its file's stem:
``paper_cartesian`` is ``experiments/paper_cartesian.toml``, ``cartesian_planar``
is ``models/cartesian_planar.xml``.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

__all__ = ["DEFAULT_EXPERIMENT", "experiment_names", "experiment_file", "model_names", "model_file",
           "experiments_dir", "models_dir"]

DEFAULT_EXPERIMENT = "paper_cartesian"
"""What ``atls run`` runs when given nothing: the paper's Sec. IV."""


def _folder(package: str) -> Path:
    return Path(str(importlib.resources.files(package)))


def experiments_dir() -> Path:
    return _folder("atls.experiments")


def models_dir() -> Path:
    return _folder("atls.models")


def experiment_names() -> list[str]:
    """The built-in experiments (suites included), by name."""
    return sorted(p.stem for p in experiments_dir().glob("*.toml"))


def model_names() -> list[str]:
    return sorted(p.stem for p in models_dir().glob("*.xml"))


def experiment_file(name: str) -> Path | None:
    """The file of the built-in experiment ``name`` (with or without ``.toml``), or None."""
    stem = name[:-5] if name.endswith(".toml") else name
    p = experiments_dir() / f"{stem}.toml"
    return p if "/" not in stem and p.is_file() else None


def model_file(name: str) -> Path | None:
    """The file of the built-in model ``name`` (with or without ``.xml``), or None."""
    stem = name[:-4] if name.endswith(".xml") else name
    p = models_dir() / f"{stem}.xml"
    return p if "/" not in stem and p.is_file() else None
