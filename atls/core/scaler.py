"""The protocol of a scaler, as the control cycle calls it: ``reset()``, then ``sample(k, t, q, qdot)``
once a sample, returning a :class:`PathSample`; and the errors a run raises for a scaler that breaks it.

The cycle (:mod:`atls.sim.control`, :mod:`atls.sim.cycle`) needs only this; building scalers by name is
:mod:`atls.scalers`'s.
"""

from __future__ import annotations

import math
from pathlib import Path as _FilePath
from typing import Any, NamedTuple, Protocol

import numpy as np

from atls.core.bounds import CTTerms
from atls.core.filter import Bounds

__all__ = ["NO_BOUNDS", "PathSample", "TIMED_MASK", "sample_problem", "ScalerError", "blame", "failure_of", "Scaler",
           "scaler_kbe", "CTTerms"]

NO_BOUNDS = Bounds(float("nan"), float("nan"), float("nan"), float("nan"))
"""Logged by scalers that compute no bounds."""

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
    """What is wrong with ``ps``, what ``sample`` returned (``None``: a PathSample whose ``x``, ``xdot``,
    ``xddot``, ``r``, ``rdot`` are finite numbers), as the end of a sentence naming the call.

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
        """The error for a ``sample()`` of ``scaler`` (named in the message) at sample ``k``, time ``t`` [s],
        whose value has ``problem`` (:func:`sample_problem`)."""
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
    """See the module text for what ``sample`` must return.

    Optional: ``kbe``, the :class:`atls.core.bounds.KBE` whose :meth:`~atls.core.bounds.KBE.terms` its
    samples carry (:func:`scaler_kbe` reads it).  A scaler that declares one reads it at each sample:
    the lean control cycle (:mod:`atls.sim.cycle`) sets it, for a run, to the same KBE built with its
    compiled evaluator (:meth:`atls.core.bounds.KBE.using`), and sets the scaler's own back after."""

    name: str

    def reset(self) -> None:
        """Return to the initial state, at rest at the start (called before a run's first ``sample``)."""
        ...

    def sample(self, k: int, t: float, q: np.ndarray, qdot: np.ndarray) -> PathSample:
        """The :class:`PathSample` of sample ``k`` (0, 1, ...) at time ``t`` [s], given the measured joint
        positions ``q`` [joint units] and velocities ``qdot`` [joint units/s] (shape ``(n,)``)."""
        ...


def scaler_kbe(scaler: Any) -> Any:
    """The KBE ``scaler`` declares (:class:`Scaler`'s optional ``kbe``), ``None`` where it declares none
    (a wrapper declares none: its inner scaler's KBE stays its inner scaler's)."""
    return getattr(scaler, "kbe", None)
