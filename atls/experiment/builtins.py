"""The package's built-ins: experiments and robot models by name (found by
:mod:`atls.sim.package_data`).  A built-in is named by its file's stem:
``paper_cartesian`` is ``experiments/paper_cartesian.toml``, ``cartesian_planar``
is ``models/cartesian_planar.xml``.
"""

from __future__ import annotations

from pathlib import Path

from atls.sim.package_data import experiments_dir, models_dir

__all__ = ["DEFAULT_EXPERIMENT", "experiment_names", "experiment_file", "model_names", "model_file",
           "experiments_dir", "models_dir"]

DEFAULT_EXPERIMENT = "paper_cartesian"
"""What ``atls run`` runs when given nothing: the paper's Sec. IV."""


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
