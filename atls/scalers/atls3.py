"""Third-order scaling: the third-order KBE feeding :class:`atls.core.filter3.ATLSFilter3`.

Each sample the KBE (:class:`atls.core.kbe3.KBE3`) turns every constraint the experiment declares
(the torque bounds (6) and joint-velocity bounds (7) as the paper's KBE does, then whichever of joint
acceleration, joint jerk, torque rate and tool speed the robot's limits carry, and any constraint of
one's own) into bounds on the path velocity, acceleration and jerk at the filter's state
``(x, xdot, xddot)``; one filter step toward ``(r, rdot, rddot)`` of the time-law follows.  The
filter's input is the path jerk, so its acceleration, and with it the commanded torque, is
continuous, and the torque rate and joint jerk it plans are within the limits a real arm's interface
checks (how far the runs keep them: docs/third_order.md, "Results").

The torque-rate and jerk bounds are the model's along the reference, without the feedback terms of
(8); ``rate_margin`` keeps a fraction of both limits back for those terms and for noise, as
``torque_margin`` does for the torque range.  By default the bounds are those of the nominal motion
(``feedback_in_bounds = false``), and the path acceleration and jerk bounds are capped
(:func:`path_caps`); an empty acceleration range is given to the filter as its midpoint.

What it cannot do yet: the acceleration and jerk bounds are state constraints for a filter driven by
the jerk, and where they change by orders of magnitude within a few samples (``Gamma' -> 0`` at a
clamped spline's end) the greedy filter's braking, planned on the current sample's bounds, fails and
the path is lost; ``atls3_lookahead`` caps the velocity ahead of that.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from atls.core.filter import Bounds
from atls.core.filter3 import ATLSFilter3, Bounds3
from atls.scalers import TORQUE_MARGIN, Option, PathSample, ScalerContext, register

__all__ = ["ATLS3Scaler", "RATE_MARGIN"]

RATE_MARGIN = Option("rate_margin", float, 0.05, "fraction of the torque-rate and jerk limits the third-order "
                     "KBE keeps back for the feedback terms and noise", low=0.0, high=1.0, high_open=True)
"""The option of the third-order scalers: what the torque-rate and jerk bounds keep back."""


FEEDBACK = Option("feedback_in_bounds", bool, False, "evaluate the bounds with the feedback terms of (8) at the "
                  "measured state, as the paper's KBE does (false: at the nominal motion, a smooth function of the "
                  "filter's own state that the jerk-driven filter can plan on)")
"""Whether the third-order bounds see the measured state."""


CAP_FACTOR = Option("cap_factor", float, 2.0, "the path acceleration and jerk bounds are capped at this many times "
                    "their largest magnitude at rest along the interior of the path (where Gamma' -> 0 they grow "
                    "without limit)", low=1.0)


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


def path_caps(kbe, path, factor: float, points: int = 101) -> tuple[float, float]:
    """``(U_cap, J_cap)``: ``factor`` times the largest finite ``|U^+-|`` and ``|J^+-|`` of ``kbe`` at rest
    (``xdot = xddot = 0``, the robot on the path) over the points of the path where ``|Gamma'|`` is at least
    a tenth of its largest value.  Where ``Gamma' -> 0`` (a clamped spline's ends) the path bounds grow
    like ``1 / |Gamma'|``; the jerk-driven filter plans its braking on bounds it takes as constant, and
    such bounds, which change by orders of magnitude within a few samples there, make its plans fail."""
    g = np.zeros((3, path.n))
    xs = np.linspace(path.x_start, path.x_end, points)
    speed = []
    for x in xs:
        path.evaluate(float(x), g)
        speed.append(float(np.linalg.norm(g[1])))
    top = max(speed)
    u = j = 0.0
    for x, sp in zip(xs, speed):
        if sp < 0.1 * top:
            continue
        path.evaluate(float(x), g)
        q = g[0].copy()
        b = kbe.evaluate(float(x), 0.0, 0.0, q, np.zeros(path.n))
        u = max([u] + [abs(v) for v in (b.u_min, b.u_max) if math.isfinite(v)])
        j = max([j] + [abs(v) for v in (b.j_min, b.j_max) if math.isfinite(v)])
    return (factor * u if u > 0 else math.inf), (factor * j if j > 0 else math.inf)


@register("atls3", options=(TORQUE_MARGIN, RATE_MARGIN, FEEDBACK, CAP_FACTOR))
class ATLS3Scaler:
    """Each sample: third-order bounds from the KBE at the filter's state, then one filter step
    toward ``(r, rdot, rddot)`` (options: ``torque_margin`` as for ``atls``, ``rate_margin``)."""

    name = "atls3"

    def __init__(self, context: ScalerContext, options: dict[str, Any]) -> None:
        self.timelaw = context.timelaw
        self.feedback = options["feedback_in_bounds"]
        self.kbe = context.kbe3(options["torque_margin"], options["rate_margin"], scaler=self.name,
                                feedback=self.feedback)
        self.x0 = context.path.x_start
        self.filter = ATLSFilter3(context.T, x0=self.x0)
        self.u_cap, self.j_cap = path_caps(self.kbe, context.path, options["cap_factor"])

    def reset(self) -> None:
        self.filter.reset(self.x0, 0.0, 0.0)

    def bounds(self, x: float, xdot: float, xddot: float, q: np.ndarray, qdot: np.ndarray):
        """The :class:`~atls.core.filter3.Bounds3` the filter is given at this state (the look-ahead
        scaler narrows the velocity bound)."""
        b = self.kbe.evaluate(x, xdot, xddot, q, qdot)
        uc, jc = self.u_cap, self.j_cap
        u_min, u_max = _clip(b.u_min, -uc, uc), _clip(b.u_max, -uc, uc)
        if u_min > u_max:  # no feasible acceleration: the midpoint, as the second-order filter's fallback
            u_min = u_max = 0.5 * (u_min + u_max)
        return Bounds3(u_min, u_max, b.v_min, b.v_max, _clip(b.j_min, -jc, jc), _clip(b.j_max, -jc, jc))

    def sample(self, k: int, t: float, q: np.ndarray, qdot: np.ndarray) -> PathSample:
        f = self.filter
        x, xdot, xddot = f.state
        b = self.bounds(x, xdot, xddot, q, qdot)
        r, rdot, rddot = self.timelaw.evaluate(t)
        s = f.step(r, rdot, rddot, b)
        return PathSample(s.x, s.xdot, s.xddot, r, rdot, Bounds(b.u_min, b.u_max, b.v_min, b.v_max),
                          s.infeasible, self.kbe.terms() if self.feedback else None)
