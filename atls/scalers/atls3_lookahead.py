"""The third-order filter under a controllable-velocity cap: ``xdot^+ = min(KBE3's xdot^+, v_c(x))``.

For a filter whose input is the jerk, the acceleration bounds of the torque (6) and of the joint
accelerations are *state* constraints: where they close in along the path faster than the jerk can
move the acceleration, the greedy filter of ``atls3`` cannot brake for them in time.  ``v_c`` is the
path's controllable velocity (:mod:`atls.core.lookahead`, the backward pass of TOPP-RA's controllable
sets), computed once when the scaler is built with the same constraints the KBE3 holds that bound the
acceleration: the torque bounds, and the joint accelerations ``qddot = Gamma' xddot + Gamma'' xdot^2``,
which have the torque's form ``a xddot + b xdot^2 + f xdot + g`` with ``a = Gamma'``, ``b = Gamma''``,
``f = g = 0`` (:class:`AccelerationRows` appends them to the model as rows of extra "joints", so the
pass takes them exactly).  The rate constraints (jerk, torque rate) have no place in that pass; the
look-ahead's margin leaves the filter room to move its acceleration at the jerk it has.

Everything else is ``atls3``, and the bound given to the filter looks ahead half a step as in
``atls_lookahead`` (:meth:`atls.scalers.atls_lookahead.ATLSLookaheadScaler._ahead`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from atls.core.dynamics import Dynamics, Limits
from atls.core.lookahead import DEFAULT_GRID, controllable_velocity
from atls.scalers import TORQUE_MARGIN, Option, ScalerContext, register
from atls.scalers.atls3 import CAP_FACTOR, FEEDBACK, RATE_MARGIN, ATLS3Scaler
from atls.scalers.atls_lookahead import ATLSLookaheadScaler

__all__ = ["ATLS3LookaheadScaler", "AccelerationRows"]

DEFAULT_MARGIN3 = 0.2
"""The look-ahead's default margin for the third-order filter: larger than the second order's 0.1,
because the jerk-driven filter reaches the planned braking only after its acceleration has ramped."""


class AccelerationRows:
    """The model ``dynamics`` with the joint accelerations appended as rows: ``tau(q, v, a)`` is
    ``[tau(q, v, a); a]`` and ``inertia_times(q, a)`` is ``[H(q) a; a]``, so that, along the path, rows
    ``n..2n-1`` are ``qddot = Gamma' xddot + Gamma'' xdot^2`` (what :func:`path_dynamics` reads off at
    ``a = Gamma''``, ``v = +-Gamma'``)."""

    def __init__(self, dynamics: Dynamics) -> None:
        self.dynamics = dynamics

    def tau(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        return np.concatenate([self.dynamics.tau(q, v, a), a])

    def inertia_times(self, q: np.ndarray, a: np.ndarray) -> np.ndarray:
        return np.concatenate([self.dynamics.inertia_times(q, a), a])


def with_acceleration_rows(limits: Limits) -> Limits:
    """``limits`` whose torque range has the joint-acceleration range ``+-qddot_max`` appended (the rows
    of :class:`AccelerationRows`)."""
    qa = limits.qddot_max
    return dataclasses.replace(limits, tau_min=np.concatenate([limits.tau_min, -qa]),
                               tau_max=np.concatenate([limits.tau_max, qa]))


@register("atls3_lookahead", options=(
    TORQUE_MARGIN,
    RATE_MARGIN,
    FEEDBACK,
    CAP_FACTOR,
    Option("lookahead_margin", float, DEFAULT_MARGIN3, "fraction of the torque and joint-acceleration ranges "
           "the look-ahead leaves unused, for the feedback terms, noise and the jerk-limited braking",
           low=0.0, high=1.0, high_open=True),
    Option("lookahead_grid", int, DEFAULT_GRID, "segments of the look-ahead's grid", low=1),
    Option("stop_at_end", bool, False, "bring the path to rest at x_end (false: the end is left free)"),
))
class ATLS3LookaheadScaler(ATLS3Scaler):
    """``atls3`` whose velocity bound is capped by the controllable velocity of the torque and
    joint-acceleration constraints (options: see the module text)."""

    name = "atls3_lookahead"

    def __init__(self, context: ScalerContext, options: dict[str, Any]) -> None:
        super().__init__(context, options)
        margin = 1.0 - (1.0 - options["torque_margin"]) * (1.0 - options["lookahead_margin"])
        dynamics, limits = context.dynamics, context.limits
        if limits.qddot_max is not None:
            dynamics, limits = AccelerationRows(dynamics), with_acceleration_rows(limits)
        self.T = context.T
        self.profile = controllable_velocity(dynamics, context.path, limits, margin=margin,
                                             n_grid=options["lookahead_grid"],
                                             v_end=0.0 if options["stop_at_end"] else math.inf)
        self.precompute_s = self.profile.seconds

    _ahead = ATLSLookaheadScaler._ahead

    def bounds(self, x: float, xdot: float, xddot: float, q: np.ndarray, qdot: np.ndarray):
        b = super().bounds(x, xdot, xddot, q, qdot)
        v_here = min(b.v_max, self.profile(x))
        return b._replace(v_max=self._ahead(x, xdot, v_here))
