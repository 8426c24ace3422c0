"""The Ruckig online trajectory generator (PyPI ``ruckig``, community version) as a scaler.

Every 1 ms cycle: the KBE's bounds (13), (15) at the current path state, then
one Ruckig update of a one-DoF trajectory from ``(x_k, xdot_k)`` to the target
``(r_k, clip(rdot_k, 0, xdot^+))`` with that cycle's asymmetric limits
``min/max_velocity = 0, xdot^+``, ``min/max_acceleration = U^-, U^+`` and
``max_jerk = inf`` (acceleration-limited, piecewise-constant acceleration).
Ruckig's state after one cycle, ``(x_{k+1}, xdot_{k+1})``, is the next state; the
acceleration handed to the controller at sample k is the cycle's mean
``(xdot_{k+1} - xdot_k) / T``, which lies in ``[U^-, U^+]``.

Ruckig plans to a *fixed* target state; it does not know that r moves, so each
cycle is a new plan (this is how an OTG is used online), and on a reachable
reference it trails r by about one sample.

Cases Ruckig cannot take, and what is done instead:

* target behind the path position (``r_k < x_k``; ``min_velocity = 0`` forbids
  going back, Ruckig raises): the velocity interface brakes to ``xdot = 0`` and
  the path waits for r (``behind`` counts these cycles while the path moves);
* target ahead but not reachable with its velocity without going back (too
  close for the change of velocity it asks; Ruckig raises): the velocity
  interface toward the target velocity (``unreachable`` counts these cycles);
* ``U^+ <= 0`` or ``U^- >= 0`` (Ruckig needs ``U^- <= 0 <= U^+``, both nonzero):
  the limits are widened to contain zero (:func:`atls.core.pathfilter.widen_to_zero`)
  and the resulting acceleration is clipped back into ``[U^-, U^+]`` (the ATLS
  filter's rule);
* ``U^+ < U^-``: the ATLS filter's midpoint, no Ruckig call;
* if the velocity interface fails too, the acceleration toward the target
  velocity, clipped (``errors`` counts these cycles).

Bounds are conditioned as for the ATLS filter, and the state is advanced by (17)
where Ruckig's state is not taken, both from :mod:`atls.core.pathfilter`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from ruckig import ControlInterface, InputParameter, OutputParameter, Ruckig, RuckigError

from atls.core.pathfilter import BoundConditioner, PathState, clip, midpoint_input, widen_to_zero
from atls.scalers import TORQUE_MARGIN, PathSample, ScalerContext, register

__all__ = ["RuckigScaler"]


@register("ruckig", options=(TORQUE_MARGIN,))
class RuckigScaler:
    """One Ruckig update per sample toward ``(r, rdot)`` clipped into the cycle's limits.

    ``torque_margin`` as for ``atls``.
    """

    name = "ruckig"

    def __init__(self, context: ScalerContext, options: dict[str, Any]) -> None:
        self.timelaw = context.timelaw
        self.T = float(context.T)
        self.kbe = context.kbe(float(options.get("torque_margin", 0.0)))
        self.otg = Ruckig(1, self.T)
        self.inp = InputParameter(1)
        self.out = OutputParameter(1)
        self.inp.max_jerk = [math.inf]
        self.inp.current_acceleration = [0.0]  # irrelevant with infinite jerk
        self.inp.target_acceleration = [0.0]
        self.held = BoundConditioner()
        self.state = PathState()
        self.x0 = context.path.x_start
        self.reset()

    @property
    def x(self) -> float:
        return self.state.x

    @x.setter
    def x(self, value: float) -> None:
        self.state.reset(float(value), self.state.xdot)

    @property
    def xdot(self) -> float:
        return self.state.xdot

    @xdot.setter
    def xdot(self, value: float) -> None:
        self.state.reset(self.state.x, float(value))

    def reset(self) -> None:
        self.state.reset(float(self.x0), 0.0)
        self.held.reset()
        self.otg.reset()
        self.unreachable = 0
        self.behind = 0
        self.errors = 0

    def _update(self, interface, target_x: float, target_v: float) -> tuple[float, float]:
        inp, out = self.inp, self.out
        inp.control_interface = interface
        inp.target_position = [target_x]
        inp.target_velocity = [target_v]
        self.otg.update(inp, out)
        return out.new_position[0], out.new_velocity[0]

    def _plan(self, x: float, xdot: float, r: float, v_target: float, lo: float, hi: float,
              v_min: float, v_max: float) -> tuple[float, float] | None:
        inp = self.inp
        inp.current_position = [x]
        inp.current_velocity = [xdot]
        inp.min_velocity = [v_min]
        inp.max_velocity = [v_max]
        inp.min_acceleration = [lo]
        inp.max_acceleration = [hi]
        if r >= x:
            try:
                return self._update(ControlInterface.Position, r, v_target)
            except RuckigError:
                self.unreachable += 1
                v_fallback = v_target
        else:
            if xdot > 0.0:
                self.behind += 1
            v_fallback = v_min  # the target is behind: stop and let r pass
        try:
            return self._update(ControlInterface.Velocity, x, v_fallback)
        except RuckigError:
            self.errors += 1
            return None

    def sample(self, k: int, t: float, q: np.ndarray, qdot: np.ndarray) -> PathSample:
        T, x, xdot = self.T, self.x, self.xdot
        bounds = self.kbe.evaluate(x, xdot, q, qdot)
        u_min, u_max, v_min, v_max = self.held(*map(float, bounds))
        r, rdot, _ = self.timelaw.evaluate(t)
        infeasible = False
        new = None
        if u_min <= u_max:
            v_target = clip(rdot, v_min, v_max)
            lo, hi = widen_to_zero(u_min, u_max)
            new = self._plan(x, xdot, r, v_target, lo, hi, v_min, v_max)
            if new is None:
                u = (v_target - xdot) / T
            else:
                u = (new[1] - xdot) / T
            if u < u_min or u > u_max:
                u = u_min if u < u_min else u_max
                new = None
        else:
            infeasible = True
            u = midpoint_input(u_min, u_max, xdot, v_min, v_max, T)
        if new is None:
            self.state.advance(u, T)  # (17)
        else:
            self.state.reset(*new)
        return PathSample(x, xdot, u, r, rdot, bounds, infeasible, self.kbe.terms())
