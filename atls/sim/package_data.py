"""Where the package's data lies: the robot models and the built-in experiments, read through
``importlib.resources``.

``models/`` and ``experiments/`` sit at the top of the repository and ship inside the package as
``atls.models`` and ``atls.experiments``, so an installed wheel finds them wherever it runs (a Ray
worker on another machine included), never through the source tree.  Here, in the simulator's layer,
so that the models are found from it; :mod:`atls.experiment.builtins` names them.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

__all__ = ["experiments_dir", "models_dir"]


def _folder(package: str) -> Path:
    return Path(str(importlib.resources.files(package)))


def experiments_dir() -> Path:
    return _folder("atls.experiments")


def models_dir() -> Path:
    return _folder("atls.models")
