"""Changes to an experiment's config by dotted keys (``experiment.duration``, ``robot.tau_max``,
``run[1].options.torque_margin``, ``run[filter].noise``), the config then read and checked again."""

from __future__ import annotations

import copy
import re
from typing import Any, Mapping

from atls.core.errors import ConfigError
from atls.experiment.config import parse_experiment
from atls.experiment.spec import Experiment

__all__ = ["override"]

_STEP = re.compile(r"([^.\[\]]+)|\[([^\]]+)\]")


def _steps(key: str) -> list[str | int]:
    """``"run[1].options.x"`` -> ``["run", 1, "options", "x"]`` (``run[filter]`` selects by name)."""
    out: list[str | int] = []
    for name, index in _STEP.findall(key):
        out.append(name if name else (int(index) if index.lstrip("-").isdigit() else index))
    return out


def _set(doc: dict, key: str, value: Any, source) -> None:
    steps = _steps(key)
    if not steps or not isinstance(steps[0], str):
        raise ConfigError(source, key, "cannot override: not a dotted key like experiment.duration or run[1].scaler")
    node = _walk(doc, steps, key, source)
    last = steps[-1]
    if isinstance(node, list):  # run.scaler: a list of tables, none chosen; run[9]: no such entry
        if not isinstance(last, int):
            raise ConfigError(source, key, f"cannot override: {_head(steps)} is a list of tables; choose one, "
                              f"like {_head(steps)}[1].{last} or {_head(steps)}[<name>].{last}")
        if not -len(node) <= last < len(node):
            raise ConfigError(source, key, f"cannot override: no entry [{last}]")
    elif isinstance(last, int):
        raise ConfigError(source, key, f"cannot override: {_head(steps)} is not a list")
    node[last] = value


def _head(steps: list[str | int]) -> str:
    """The dotted key of ``steps`` but the last (what the last step is taken from)."""
    return "".join(f"[{s}]" if isinstance(s, int) else (f".{s}" if i else s) for i, s in enumerate(steps[:-1]))


def _walk(node: Any, steps: list[str | int], key: str, source) -> Any:
    """The table or list that the last of ``steps`` is set in (tables made on the way)."""
    for i, step in enumerate(steps[:-1]):
        if isinstance(step, str) and isinstance(node, list):  # run[filter]: the table of that name
            node = next((t for t in node if isinstance(t, dict) and t.get("name") == step), None)
            if node is None:
                raise ConfigError(source, key, f"cannot override: no table named {step!r}")
            continue
        if isinstance(step, int):
            if not isinstance(node, list) or not -len(node) <= step < len(node):
                raise ConfigError(source, key, f"cannot override: no entry [{step}]")
            node = node[step]
            continue
        if not isinstance(node, dict):
            raise ConfigError(source, key, f"cannot override: {_head(steps[: i + 1])} is not a table")
        nxt = steps[i + 1]
        if step not in node or not isinstance(node[step], (dict, list)):
            node[step] = [] if isinstance(nxt, int) else {}
        node = node[step]
    return node


def override(experiment: Experiment, changes: Mapping[str, Any]) -> Experiment:
    """``experiment`` with ``changes`` (dotted keys to values) set in its config, validated again; a
    key that names no place in the config is a :class:`ConfigError` naming the key."""
    doc = copy.deepcopy(experiment.raw)
    for key, value in changes.items():
        _set(doc, key, value, experiment.source)
    return parse_experiment(experiment.source, doc)
