"""Scalers: what turns the nominal time-law r(t) into the path motion (x, xdot, xddot).

The protocol
------------
A scaler is an object with ``name``, ``reset()`` and ``sample(k, t, q, qdot)``:

* ``reset()`` puts it back in the state it was built in (a run calls it first;
  one built scaler serves several runs in turn).
* ``sample(k, t, q, qdot)`` is called once per control sample ``k``, at the
  sampling instant ``t = k T``, with the *measured* joint state (noise
  included).  It returns a :class:`PathSample`: the path motion
  ``(x_k, xdot_k, xddot_k)`` the controller tracks at this sample (the
  controller turns it into ``q_d = Gamma(x)``, ``qdot_d = Gamma'(x) xdot``,
  ``qddot_d = Gamma''(x) xdot^2 + Gamma'(x) xddot``, eqs. (1), (3), (4), and
  applies the computed torque (8)), the nominal ``(r(t), rdot(t))`` it was made
  from, the bounds it worked under (for the log and the metrics; ``NO_BOUNDS``
  when it computes none) and whether the acceleration range was empty.

Computed-torque terms.  ``PathSample.terms`` is ``None``, or a
:class:`CTTerms` ``(g, qdot_d, b1, b2)`` that the scaler has *already
evaluated for this very sample*: ``g = [Gamma(x_k), Gamma'(x_k), Gamma''(x_k)]``,
``qdot_d = Gamma'(x_k) xdot_k``, and ``b1``, ``b2`` of eqs. (10)-(11) at
``(x_k, xdot_k)`` and the measured ``(q, qdot)`` given to ``sample``, with the
run's own dynamics model (``context.dynamics``) and gains (``context.kp``,
``context.kv``).  Then ``b1 xddot_k + b2`` *is* the law (8) (that is eq. (9)),
and the controller uses it instead of evaluating (8) again: the paper's point
that the KBE reuses the controller's terms.  A scaler must not hand terms from
another state, model or gains (the run would then apply a torque that is not
(8)); ``tests/test_scalers.py`` checks the identity for every built-in scaler.
The arrays may be buffers the scaler reuses: they are read before the next call.

A scaler is registered by name with :func:`register`, which also declares its
options (:class:`atls.options.Option`); :func:`build` checks the options given
against the declaration and fills in the defaults.  Names resolve through one
:class:`atls.registry.Registry`: the built-ins (every module of this package),
the ``atls.scalers`` entry points of installed packages, and
``package.module:attribute`` references.  A plugin's entry is a factory
``factory(context, options) -> Scaler``; its options reach it unchanged unless
it declares them in an attribute ``atls_options`` (a tuple of ``Option``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path as _FilePath
from typing import Any, Callable, NamedTuple, Protocol, Sequence

import numpy as np

from atls.bounds import CTTerms
from atls.errors import AtlsError
from atls.filter import Bounds
from atls.options import Option, OptionError, effective_options
from atls.paths import Path
from atls.registry import Registry, UnknownName
from atls.robots import InverseDynamics, Limits, Robot
from atls.timelaws import TimeLaw

__all__ = ["CTTerms", "PathSample", "Scaler", "ScalerContext", "ScalerFactory", "register", "build", "names",
           "options_of", "effective", "unavailable", "REGISTRY", "NO_BOUNDS", "Option", "OptionError",
           "UnknownName", "TORQUE_MARGIN", "COMPENSATED", "ScalerError", "TIMED_MASK", "sample_problem",
           "blame", "failure_of"]

NO_BOUNDS = Bounds(float("nan"), float("nan"), float("nan"), float("nan"))
"""Logged by scalers that compute no bounds."""

TORQUE_MARGIN = Option("torque_margin", float, 0.0, "fraction of the torque range (6) the KBE keeps back "
                       "for the feedback terms and noise (0: the paper's setting)", low=0.0, high=1.0,
                       high_open=True)
"""The option every KBE-based scaler shares."""

COMPENSATED = Option("compensated", bool, True, "keep the filter's state (17) in double-word arithmetic, "
                     "so that it settles in exactly the minimum number of steps (false: plain doubles, "
                     "bit for bit atls 0.1, one step late on some long moves)")
"""The option of the scalers built on the variable-structure filter."""


class PathSample(NamedTuple):
    """One sample of a scaler: the path motion, the reference, the bounds, and optional (9) terms."""

    x: float
    xdot: float
    xddot: float
    r: float
    rdot: float
    bounds: Bounds = NO_BOUNDS
    infeasible: bool = False
    terms: CTTerms | None = None


TIMED_MASK = 15
"""A run times the ``sample`` calls whose ``k & TIMED_MASK == 0`` (one in 16): the median of those
says whether the scaler keeps up with the sample time (timing every call would cost the lean cycle
two clock reads a sample; this costs a test of ``k``)."""


def sample_problem(ps: Any) -> str | None:
    """What is wrong with what ``sample`` returned (``None``: a PathSample of finite numbers).

    Called where the run cannot go on: the cycle itself checks only the type (a check of five
    floats a sample would cost it about 0.1 us), the run checks the logged values once at its end."""
    if not isinstance(ps, PathSample):
        size = f" of {len(ps)} items" if isinstance(ps, tuple) else ""
        return f"returned {type(ps).__name__}{size}, not a PathSample"
    for name, v in zip(PathSample._fields[:5], ps):
        try:
            finite = math.isfinite(v)
        except TypeError:  # not a number at all
            finite = False
        if not finite:
            return f"returned {name} = {v!r}, not a finite number"
    return None


class ScalerError(RuntimeError):
    """A scaler that broke its protocol in a run: ``sample()`` returned what is not a PathSample of
    finite numbers, or ``reset()`` or ``sample()`` raised an exception that would end the command
    (``SystemExit``, ``GeneratorExit``: see :func:`blame`).  The message names the call and the sample."""

    @classmethod
    def returned(cls, scaler: Any, problem: str, k: int, t: float) -> "ScalerError":
        """The error for a ``sample()`` at ``k`` whose value has ``problem`` (:func:`sample_problem`)."""
        return cls(f"{_label(scaler)}: sample({_at(k, t)}) {problem}")


def blame(exc: BaseException, scaler: Any, call: str, k: int | None = None, t: float | None = None) -> BaseException:
    """What a run raises for ``exc`` from ``scaler.<call>()`` (at sample ``k``, time ``t``; not for an
    interrupt): an Exception itself, with a note naming the scaler, the call and where it raised
    (:func:`failure_of` reads it back); another BaseException (``SystemExit``) as a ScalerError
    saying so, for it would otherwise end the command."""
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    where = f" (at {_FilePath(tb.tb_frame.f_code.co_filename).name}:{tb.tb_lineno})" if tb is not None else ""
    text = str(exc)
    failure = (f"{_label(scaler)}: {call}({_at(k, t)}) raised {type(exc).__name__}"
               f"{': ' + text if text else ''}{where}")
    if not isinstance(exc, Exception):
        return ScalerError(failure)
    exc.add_note(failure)
    exc.atls_failure = failure  # type: ignore[attr-defined]
    return exc


def failure_of(exc: BaseException) -> str | None:
    """The one-line account of a scaler's failure that ``exc`` carries (:func:`blame`,
    :class:`ScalerError`), or ``None`` where the scaler is not the one to blame."""
    return str(exc) if isinstance(exc, ScalerError) else getattr(exc, "atls_failure", None)


def _label(scaler: Any) -> str:
    inner = getattr(scaler, "inner", scaler)  # a timing wrapper: name the scaler it wraps
    return f"scaler {getattr(inner, 'name', type(inner).__name__)!r}"


def _at(k: int | None, t: float | None) -> str:
    return "" if k is None else f"k={k}, t={t:.6g}"


class Scaler(Protocol):
    """See the module text for what ``sample`` must return."""

    name: str

    def reset(self) -> None: ...

    def sample(self, k: int, t: float, q: np.ndarray, qdot: np.ndarray) -> PathSample: ...


@dataclass
class ScalerContext:
    """What a scaler may use: the robot, the run's dynamics model, the path, the time-law, limits, gains."""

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


ScalerFactory = Callable[[ScalerContext, dict[str, Any]], Scaler]


def _load_builtin(registry: Registry) -> None:
    # Every module of this package registers its scaler when imported: a new scaler is a new file.
    import importlib
    import pkgutil

    for info in pkgutil.iter_modules(__path__):
        try:
            importlib.import_module(f"{__name__}.{info.name}")
        except ModuleNotFoundError as exc:  # a peer whose library is not installed
            registry.problem(info.name, f"needs the package {exc.name!r} (pip install {exc.name})")


REGISTRY = Registry("scaler", "atls.scalers", _load_builtin)


def register(name: str, options: Sequence[Option] = ()) -> Callable[[ScalerFactory], ScalerFactory]:
    """Class decorator: make a scaler buildable by ``name`` and declare its options."""

    def deco(factory):
        factory.atls_options = tuple(options)
        REGISTRY.add(name, factory)
        return factory

    return deco


def names() -> list[str]:
    return REGISTRY.names()


def unavailable() -> dict[str, str]:
    """Scaler modules and plugins that could not be loaded, with the reason."""
    return REGISTRY.problems()


def options_of(name: str) -> tuple[Option, ...] | None:
    """The options ``name`` declares, or ``None`` when it declares none (an undeclared plugin)."""
    declared = getattr(REGISTRY.resolve(name), "atls_options", None)
    return None if declared is None else tuple(declared)


def effective(name: str, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """The options ``name`` runs with: its declared defaults updated with ``options``, checked
    (:class:`OptionError` when one is unknown, of the wrong type or out of range)."""
    return effective_options(options_of(name), options)


def build(name: str, context: ScalerContext, options: dict[str, Any] | None = None) -> Scaler:
    """A scaler ``name`` for ``context``, with its effective options (see :func:`effective`)."""
    factory = REGISTRY.resolve(name)
    options = effective(name, options)
    try:
        return factory(context, options)
    except (KeyboardInterrupt, AtlsError):  # an interrupt, or a problem of the config the factory names
        raise
    except BaseException as exc:  # the plugin's own failure (SystemExit too): told as the scaler's
        raise blame(exc, _Named(name), "factory") from None


class _Named:
    """A stand-in for a scaler not yet built, for :func:`blame`'s message."""

    def __init__(self, name: str) -> None:
        self.name = name
