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
options (:class:`atls.core.options.Option`); :func:`build` checks the options given
against the declaration and fills in the defaults.  Names resolve through one
:class:`atls.core.registry.Registry`: the built-ins (every module of this package),
the ``atls.scalers`` entry points of installed packages, and
``package.module:attribute`` references.  A plugin's entry is a factory
``factory(context, options) -> Scaler``; its options reach it unchanged unless
it declares them in an attribute ``atls_options`` (a tuple of ``Option``).
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from atls.core.bounds import KBE, CTTerms
from atls.core.dynamics import Limits
from atls.core.errors import AtlsError
from atls.core.options import Option, OptionError, effective_options
from atls.core.paths import GeometricPath
from atls.core.registry import Registry, UnknownName
from atls.core.scaler import NO_BOUNDS, TIMED_MASK, PathSample, Scaler, ScalerError, blame, failure_of, sample_problem
from atls.core.timelaws import TimeLaw
from atls.sim.robots import InverseDynamics, Robot

__all__ = ["CTTerms", "PathSample", "Scaler", "ScalerContext", "ScalerFactory", "register", "build", "names",
           "options_of", "effective", "unavailable", "REGISTRY", "NO_BOUNDS", "Option", "OptionError",
           "UnknownName", "TORQUE_MARGIN", "COMPENSATED", "ScalerError", "TIMED_MASK", "sample_problem",
           "blame", "failure_of"]

TORQUE_MARGIN = Option("torque_margin", float, 0.0, "fraction of the torque range (6) the KBE keeps back "
                       "for the feedback terms and noise (0: the paper's setting)", low=0.0, high=1.0,
                       high_open=True)
"""The option every KBE-based scaler shares."""

COMPENSATED = Option("compensated", bool, True, "keep the filter's state (17) in double-word arithmetic, "
                     "so that it settles in exactly the minimum number of steps (false: plain doubles, "
                     "bit for bit atls 0.1, one step late on some long moves)")
"""The option of the scalers built on the variable-structure filter."""


@dataclass
class ScalerContext:
    """What a scaler may use: the robot, the run's dynamics model, the path, the time-law, limits, gains."""

    robot: Robot
    dynamics: InverseDynamics
    path: GeometricPath
    timelaw: TimeLaw
    limits: Limits
    kp: np.ndarray
    kv: np.ndarray
    T: float
    duration: float
    extras: dict[str, Any] = field(default_factory=dict)
    path_kind: str | None = None
    """The ``[path] kind`` the path was built from (named in a config error about the path)."""
    constraints: tuple = ()
    """Constraints of one's own the experiment declares (``[[constraint]]``, built from the
    ``atls.constraints`` registry), for the third-order KBE beside those of the robot's limits."""

    def kbe(self, torque_margin: float = 0.0) -> KBE:
        """The KBE (9)-(15) of this run's dynamics model, path, limits and gains, with ``torque_margin``
        (:data:`TORQUE_MARGIN`)."""
        return KBE(self.dynamics, self.path, self.limits, self.kp, self.kv, torque_margin=torque_margin)

    def kbe3(self, torque_margin: float = 0.0, rate_margin: float = 0.0, scaler: str = "a third-order scaler",
             *, feedback: bool = True):
        """The third-order KBE (:class:`atls.core.kbe3.KBE3`) of this run: the KBE's torque and velocity
        bounds, then every constraint the robot's limits declare (:func:`atls.core.constraints.from_limits`:
        joint acceleration, joint jerk and torque rate, the last two shrunk by ``rate_margin``, and the
        tool speed on the robot's tool frame) and the experiment's own :attr:`constraints`.  A
        :class:`~atls.core.paths.MissingDerivatives` names the path kind when the path has no third
        derivative.  ``feedback=False`` leaves the feedback terms of (8) out of ``b2`` (11): the bounds of
        the nominal motion, whose terms are then not the law (8)."""
        from atls.core.constraints import from_limits
        from atls.core.kbe3 import KBE3
        from atls.core.paths import require_derivatives

        require_derivatives(self.path, 3, self.path_kind, f"the scaler {scaler!r}")
        limits = self.limits
        if limits.qdddot_max is not None:  # the reference jerk leaves room for the feedback, as the torque rate
            limits = dataclasses.replace(limits, qdddot_max=limits.qdddot_max * (1.0 - rate_margin))
        tool = getattr(self.robot, "tool", None)
        frame_id = getattr(tool, "pin_frame_id", None)
        own = from_limits(limits, frame_id=frame_id, rate_margin=rate_margin) + tuple(self.constraints)
        kp, kv = (self.kp, self.kv) if feedback else (np.zeros_like(self.kp), np.zeros_like(self.kv))
        return KBE3(self.dynamics, self.path, self.limits, kp, kv, torque_margin, constraints=own,
                    path_kind=self.path_kind)


ScalerFactory = Callable[[ScalerContext, dict[str, Any]], Scaler]


def _load_builtin(registry: Registry) -> None:
    # Every module of this package registers its scaler when imported: a new scaler is a new file.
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
