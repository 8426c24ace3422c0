"""Path-velocity scaling in the manner of Dahl & Nielsen (IEEE TRA 6(5), 1990; the paper's ref. [13]).

The time-law is used as a velocity profile over the path: at path position x
the planned velocity and acceleration are those of the nominal time-law at
the time it passes x,

    tau(x) = r^{-1}(x) = sup{tau in [0, t_end] : r(tau) <= x},
    v_p(x) = rdot(tau(x)),   a_p(x) = rddot(tau(x)),

and the path acceleration that keeps the motion on that profile,
``u = a_p(x_k) + (v_p(x_k) - xdot_k) / T`` (dead-beat on the velocity error, with
the profile's own acceleration as feedforward, so that a profile starting from
rest is left at once), is clipped online to the KBE's bounds (13), (15):
``xddot in [U^-, U^+]`` and ``xdot_{k+1} = xdot_k + T u in [0, xdot^+]``.  The state
is then advanced by the double integrator (17), like the ATLS filter's.

Where the torque bounds leave no room for the velocity bound (braking harder
than ``U^-`` would be needed), the torque bound wins and the velocity bound is
left; where ``U^+ < 0`` would reverse the path, the path stops instead
(``xdot_{k+1} = 0``).  An empty range ``U^+ < U^-`` gets the ATLS filter's midpoint;
the bounds are conditioned and the state advanced as the ATLS filter does
(:mod:`atls.core.pathfilter`).

Nothing here knows the clock: after a saturation the motion returns to the
velocity planned *for the current position*, so time lost is never made up
(the argument of the paper's Sec. I).  ``t - tau(x)`` is the accumulated delay,
readable as ``lag`` after each sample.  A flat stretch of r (an idle start)
is skipped, since ``tau`` is the end of the stretch.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from atls.core.pathfilter import BoundConditioner, PathState, StateReadout, midpoint_input
from atls.core.timelaws import TimeLawInverse
from atls.scalers import TORQUE_MARGIN, PathSample, ScalerContext, register

__all__ = ["DahlNielsenScaler"]


@register("dahl_nielsen", options=(TORQUE_MARGIN,))
class DahlNielsenScaler(StateReadout):
    """The velocity planned for the current path position, with the path acceleration clipped to the KBE's bounds.

    ``torque_margin`` as for ``atls``.
    """

    name = "dahl_nielsen"

    def __init__(self, context: ScalerContext, options: dict[str, Any]) -> None:
        self.timelaw = context.timelaw
        self.T = float(context.T)
        self.kbe = context.kbe(float(options.get("torque_margin", 0.0)))
        self.profile = TimeLawInverse(context.timelaw, self.T)
        self.held = BoundConditioner()
        self.state = PathState()
        self.x0 = context.path.x_start
        self.reset()

    def reset(self) -> None:
        self.state.reset(float(self.x0), 0.0)
        self.lag = 0.0
        self.profile.reset()
        self.held.reset()

    def sample(self, k: int, t: float, q: np.ndarray, qdot: np.ndarray) -> PathSample:
        T, x, xdot = self.T, self.x, self.xdot
        bounds = self.kbe.evaluate(x, xdot, q, qdot)
        u_min, u_max, v_min, v_max = self.held(*map(float, bounds))
        tau, v_p, a_p = self.profile(x)
        self.lag = t - tau
        u = a_p + (v_p - xdot) / T
        infeasible = False
        if u_min <= u_max:
            lo_v = (v_min - xdot) / T
            hi_v = (v_max - xdot) / T
            lo = u_min if u_min > lo_v else lo_v
            hi = u_max if u_max < hi_v else hi_v
            if lo <= hi:
                u = lo if u < lo else (hi if u > hi else u)
            elif hi_v < u_min:
                u = u_min  # the velocity bound would need more braking than the torques allow
            else:
                u = lo_v  # U^+ < -xdot / T: stop rather than run the path backwards
        else:
            infeasible = True
            u = midpoint_input(u_min, u_max, xdot, v_min, v_max, T)
        self.state.advance(u, T)  # (17)
        r, rdot, _ = self.timelaw.evaluate(t)
        return PathSample(x, xdot, u, r, rdot, bounds, infeasible, self.kbe.terms())
