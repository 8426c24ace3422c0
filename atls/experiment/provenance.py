"""What produced a result: the config's hash, the versions of the libraries, the filter core.

``summary.json``, the sweep table and the benchmark report record these, so that
a figure can be traced to the code and the config that made it.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.metadata
import json
from pathlib import Path
from typing import Any

from atls.core import filter as filters
from atls.experiment.prepare import model_path

__all__ = ["config_hash", "versions", "provenance", "DISTRIBUTIONS"]

DISTRIBUTIONS = ("atls", "mujoco", "pin", "numpy", "scipy", "rerun-sdk", "ruckig", "toppra")
"""The distributions whose versions a result records."""


def config_hash(experiment) -> str:
    """A fingerprint of the experiment: its config but the ``[sweep]``/``[expected]`` sections,
    and the model file's bytes (16 hex digits): the MJCF file, or the URDF of a URDF model (a
    file or an ``example-robot-data:`` reference; left out where it is not installed)."""
    doc = {k: v for k, v in experiment.raw.items() if k not in ("sweep", "expected")}
    if not doc:  # built in Python, not from a document: the validated data
        doc = {"experiment": repr(experiment.replace(source=Path(), raw={}))}
    h = hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode())
    with contextlib.suppress(OSError, ValueError):
        h.update(model_path(experiment.model).read_bytes())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def versions() -> dict[str, str | None]:
    """The installed version of each of :data:`DISTRIBUTIONS` (``None`` where one is missing)."""
    out: dict[str, str | None] = {}
    for name in DISTRIBUTIONS:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def provenance(experiment) -> dict[str, Any]:
    """The config hash, the versions and the filter core, as summary.json records them."""
    return {"config_hash": config_hash(experiment), "versions": versions(), "filter_core": filters.IMPLEMENTATION}
