"""Scalers: what turns the nominal time-law r(t) into the path motion (x, xdot, xddot).

Every scaler has the same small interface, so the run loop never branches on
its kind: ``reset()`` and ``sample(k, t, q, qdot) -> PathSample``, called once
per control sample with the measured joint state.  A scaler is registered by
name with :func:`register`; ``build(name, context, options)`` makes one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, NamedTuple, Protocol

import numpy as np

from atls.bounds import CTTerms
from atls.filter import Bounds
from atls.paths import Path
from atls.robots import InverseDynamics, Limits, Robot
from atls.timelaws import TimeLaw

__all__ = ["CTTerms", "PathSample", "Scaler", "ScalerContext", "register", "build", "names", "NO_BOUNDS"]

NO_BOUNDS = Bounds(float("nan"), float("nan"), float("nan"), float("nan"))
"""Logged by scalers that compute no bounds."""


class PathSample(NamedTuple):
    """The path motion for one control sample, the nominal reference ``(r, rdot)``
    it was made from, the bounds it was made under, and (from KBE-based scalers)
    the computed-torque terms, which the controller then reuses."""

    x: float
    xdot: float
    xddot: float
    r: float
    rdot: float
    bounds: Bounds = NO_BOUNDS
    infeasible: bool = False
    terms: CTTerms | None = None


class Scaler(Protocol):
    name: str

    def reset(self) -> None: ...

    def sample(self, k: int, t: float, q: np.ndarray, qdot: np.ndarray) -> PathSample: ...


@dataclass
class ScalerContext:
    """What a scaler may use: the robot, its dynamics, the path, the time-law, limits, gains."""

    robot: Robot
    dynamics: InverseDynamics
    path: Path
    timelaw: TimeLaw
    limits: Limits
    kp: np.ndarray
    kv: np.ndarray
    T: float
    duration: float
    extras: dict[str, Any] = field(default_factory=dict)


_REGISTRY: dict[str, Callable[[ScalerContext, dict[str, Any]], Scaler]] = {}
_UNAVAILABLE: dict[str, str] = {}
_OPTIONS: dict[str, dict[str, type | tuple[type, ...]]] = {}


def register(name: str, options: dict[str, type | tuple[type, ...]] | None = None):
    """Class decorator: make a scaler buildable by ``name``, with its option names and types."""

    def deco(factory):
        _REGISTRY[name] = factory
        _OPTIONS[name] = dict(options or {})
        return factory

    return deco


def _load_builtin() -> None:
    # Every module of this package registers its scalers when imported; importing
    # them on first use keeps `import atls` light and adds new scalers by adding files.
    import importlib
    import pkgutil

    for info in pkgutil.iter_modules(__path__):
        try:
            importlib.import_module(f"{__name__}.{info.name}")
        except ModuleNotFoundError as exc:  # a peer whose library is not installed
            _UNAVAILABLE[info.name] = f"needs the package {exc.name!r} (pip install {exc.name})"


def names() -> list[str]:
    _load_builtin()
    return sorted(_REGISTRY)


def unavailable() -> dict[str, str]:
    """Scaler modules that could not be imported, with the reason (a missing package)."""
    _load_builtin()
    return dict(_UNAVAILABLE)


def options_of(name: str) -> dict[str, type | tuple[type, ...]]:
    _load_builtin()
    return _OPTIONS[name]


def build(name: str, context: ScalerContext, options: dict[str, Any] | None = None) -> Scaler:
    _load_builtin()
    if name not in _REGISTRY:
        hint = "".join(f"; module {m} {why}" for m, why in sorted(_UNAVAILABLE.items()))
        raise KeyError(f"unknown scaler {name!r}; known: {', '.join(sorted(_REGISTRY))}{hint}")
    return _REGISTRY[name](context, dict(options or {}))
