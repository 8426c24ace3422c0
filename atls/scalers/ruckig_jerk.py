"""The Ruckig online trajectory generator (PyPI ``ruckig``, community version) with a finite jerk, as a scaler.

Every 1 ms cycle: the third-order KBE's bounds (:class:`atls.core.kbe3.KBE3`, the run's
:meth:`atls.scalers.ScalerContext.kbe3`: eqs. (9)-(15) for the torque (6) and velocity (7) bounds, with the
acceleration, jerk, torque-rate and tool-speed limits the robot declares and the experiment's own
constraints on top) at the current path state ``(x_k, xdot_k, xddot_k)``, then one Ruckig update of a
one-DoF trajectory from that state to the target

    position r_k,  velocity clip(rdot_k, 0, xdot^+),  acceleration clip(rddot_k, U^-, U^+)

(the reference's own acceleration where the target velocity is ``rdot_k`` itself; 0 where the velocity
is clipped, for then the target sits on a bound it must not leave), with that cycle's limits
``min/max_velocity = 0, xdot^+``, ``min/max_acceleration = U^-, U^+`` and ``max_jerk = min(-J^-, J^+)``
(Ruckig's jerk bound is symmetric: the smaller magnitude).  Ruckig's state after one cycle,
``(x_{k+1}, xdot_{k+1}, xddot_{k+1})``, is the next state; the sample hands the controller the state at
``k``, its acceleration ``xddot_k`` included, so the jerk over the sample is ``(xddot_{k+1} - xddot_k)/T``.
With no jerk limit declared (``J^+ = inf``) Ruckig plans acceleration-limited profiles, as ``ruckig``.
Ruckig plans to a fixed target; each cycle is a new plan (see ``ruckig``).

Where Ruckig is not called, or fails, the *jerk step* holds for the cycle the jerk that reaches a target
acceleration ``a*`` in one cycle, clipped into the whole range ``[J^-, J^+]`` (:func:`step_jerk`; into
``[-M, M]``, ``M`` the larger magnitude of its ends, where that range holds no jerk toward ``a*``: the
jerk limit gives way to the acceleration and velocity bounds), integrated exactly
(:func:`jerk_step`, whose velocity is kept ``>= 0``, as Ruckig's is: the path does not go back).  ``a*`` is first made
velocity-safe (:func:`velocity_safe`): no larger than what the jerk the step may use can still bring to
zero at ``xdot^+``, which the ATLS filter's one-step velocity clip would not be with a finite jerk (an
acceleration bound that runs away, ``U^-`` of a joint whose ``Gamma'`` crosses zero, would be chased
beyond the velocity bound).  The cases, in the order they are tested, and the counter of each (cycles):

* ``U^+ < U^-`` (no acceleration meets the bounds): ``a*`` the midpoint of the two bounds, as the ATLS
  filter's, no Ruckig call (``infeasible`` on the sample);
* ``min(-J^-, J^+) <= 0``: the jerk range excludes zero (the drift ``3 Gamma'' xdot xddot + Gamma''' xdot^3``
  alone crosses a jerk limit, or a torque-rate bound does) or is empty: ``a*`` the nearest acceleration
  in ``[U^-, U^+]``, no Ruckig call (``jerk_excluded``);
* else Ruckig, the range widened to contain zero where ``U^+ <= 0`` or ``U^- >= 0`` (Ruckig needs
  ``U^- < 0 < U^+``; :func:`atls.core.pathfilter.widen_to_zero`):

  - target behind the path position (``r_k < x_k``): the velocity interface brakes to ``xdot = 0`` and
    the path waits for r (``behind``, counted while the path moves);
  - target ahead but not reachable with its velocity and acceleration without going back (Ruckig
    raises): the velocity interface toward the target velocity (``unreachable``);
  - the velocity interface fails too (Ruckig raises): the jerk step, ``a*`` the acceleration that brings
    the velocity to the target's in one cycle, clipped into ``[U^-, U^+]`` (``errors``);
  - Ruckig's new acceleration outside ``[U^-, U^+]``: inside the widened range only, or on its way back
    into the range after the bounds moved faster than the jerk let the acceleration follow (Ruckig
    brakes it back at its symmetric jerk): the jerk step, ``a*`` that acceleration clipped into the
    range, back at the whole jerk range's pace (``clipped``).

So every sample's jerk lies in its cycle's ``[J^-, J^+]``, except the jerk steps toward an ``a*`` that
range points away from, or where it is empty (``gave_way`` counts them).  Acceleration
and velocity bounds are conditioned as for the ATLS filter (:class:`atls.core.pathfilter.BoundConditioner`),
the jerk range by :class:`JerkHold` (NaN keeps the last).  The sample logs the KBE's
``(U^-, U^+, 0, xdot^+)`` (the log has no jerk column); ``jerk_range`` is the last cycle's ``(J^-, J^+)``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from ruckig import ControlInterface, InputParameter, OutputParameter, Ruckig, RuckigError

from atls.core.filter import Bounds
from atls.core.pathfilter import BoundConditioner, clip, widen_to_zero
from atls.scalers import TORQUE_MARGIN, PathSample, ScalerContext, register

__all__ = ["RuckigJerkScaler", "JerkHold", "ruckig_target", "symmetric_jerk", "step_jerk", "velocity_safe",
           "jerk_step"]

_INF = math.inf


def symmetric_jerk(j_min: float, j_max: float) -> float:
    """Ruckig's symmetric jerk bound from the range ``[j_min, j_max]`` [path units/s^3]: ``min(-j_min, j_max)``
    (``<= 0`` where the range excludes zero or is empty)."""
    return min(-j_min, j_max)


def ruckig_target(r: float, rdot: float, rddot: float, u_min: float, u_max: float, v_min: float,
                  v_max: float) -> tuple[float, float, float]:
    """The target state of one cycle's Ruckig plan: position ``r``, velocity ``clip(rdot, v_min, v_max)``
    and acceleration ``clip(rddot, u_min, u_max)``, or 0 where the velocity was clipped (the target then
    sits on a velocity bound it must not cross).  ``r``, ``rdot``, ``rddot``: the reference [path units,
    /s, /s^2]; ``[u_min, u_max]``, ``[v_min, v_max]``: the cycle's acceleration and velocity ranges."""
    v = clip(rdot, v_min, v_max)
    a = clip(rddot, u_min, u_max) if v == rdot else 0.0
    return r, v, a


def step_jerk(a_target: float, xddot: float, j_min: float, j_max: float, T: float) -> float:
    """The jerk [path units/s^3] that takes the acceleration from ``xddot`` to ``a_target`` [path units/s^2]
    in one cycle of ``T`` [s], clipped into ``[j_min, j_max]``; into ``[-M, M]``, ``M`` the larger magnitude
    of the two ends, where that range holds no jerk toward ``a_target`` (it is empty, or excludes zero on
    the other side).

    A jerk range that excludes zero comes from the drift ``3 Gamma'' xdot xddot + Gamma''' xdot^3`` of a
    joint whose ``Gamma'`` is small; obeying it against the acceleration target would drive the
    acceleration on, the drift with it and the range further (a runaway seen on the Panda): the jerk
    limit gives way to the acceleration and velocity bounds then."""
    need = (a_target - xddot) / T
    if j_max < j_min or (need < 0.0 < j_min) or (need > 0.0 > j_max):
        m = max(abs(j_min), abs(j_max))
        j_min, j_max = -m, m
    return clip(need, j_min, j_max)


def velocity_safe(a: float, xdot: float, v_min: float, v_max: float, jerk_down: float, jerk_up: float,
                  T: float) -> float:
    """The acceleration ``a`` [path units/s^2] clipped so that the jerk can still bring it to zero as the
    velocity ``xdot`` reaches a bound of ``[v_min, v_max]`` [path units/s]:

        -sqrt(2 jerk_up (xdot - v_min)) <= a <= sqrt(2 jerk_down (v_max - xdot))

    ``jerk_down``, ``jerk_up`` [path units/s^3] the magnitudes available to lower and to raise the
    acceleration.  A velocity beyond a bound gives the acceleration that brings it back in the same way,
    of the other sign; an infinite jerk gives :func:`atls.core.pathfilter.midpoint_input`'s one-step
    clip, ``(v - xdot) / T`` with the sample time ``T`` [s], of which this is the jerk-limited analogue."""
    return clip(a, _side(v_min - xdot, jerk_up, T), _side(v_max - xdot, jerk_down, T))


def _side(gap: float, jerk: float, T: float) -> float:
    """The acceleration limit ``sign(gap) sqrt(2 jerk |gap|)`` for a velocity ``gap`` to a bound (``gap / T``
    for an infinite ``jerk``, ``+-inf`` for an infinite gap)."""
    if not -_INF < gap < _INF:
        return gap
    if not jerk < _INF:
        return gap / T
    return math.copysign(math.sqrt(2.0 * jerk * abs(gap)), gap)


def jerk_step(x: float, xdot: float, xddot: float, jerk: float, T: float) -> tuple[float, float, float]:
    """The state after holding ``jerk`` [path units/s^3] for ``T`` [s] from ``(x, xdot, xddot)``:
    ``x + xdot T + xddot T^2/2 + jerk T^3/6``, ``xdot + xddot T + jerk T^2/2``, ``xddot + jerk T``, with a
    velocity that would turn negative held at 0 (and the position not going back)."""
    x1 = x + T * (xdot + T * (0.5 * xddot + T * jerk / 6.0))
    v1 = xdot + T * (xddot + 0.5 * T * jerk)
    if v1 < 0.0:
        return max(x1, x), 0.0, xddot + T * jerk
    return x1, v1, xddot + T * jerk


class JerkHold:
    """The jerk range ``[J^-, J^+]`` of one sample conditioned: a NaN keeps the last value of its side
    (initially unbounded, ``(-inf, inf)``)."""

    __slots__ = ("j_min", "j_max")

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget the last bounds (before a new run)."""
        self.j_min, self.j_max = -_INF, _INF

    def __call__(self, j_min: float, j_max: float) -> tuple[float, float]:
        if j_min == j_min:
            self.j_min = j_min
        if j_max == j_max:
            self.j_max = j_max
        return self.j_min, self.j_max


@register("ruckig_jerk", options=(TORQUE_MARGIN,))
class RuckigJerkScaler:
    """One finite-jerk Ruckig update per sample toward ``(r, rdot, rddot)`` clipped into the cycle's
    third-order bounds.

    ``torque_margin`` as for ``atls`` (the torque range only; the jerk and torque-rate bounds are not
    shrunk).
    """

    name = "ruckig_jerk"

    def __init__(self, context: ScalerContext, options: dict[str, Any]) -> None:
        self.timelaw = context.timelaw
        self.T = float(context.T)
        margin = float(options.get("torque_margin", 0.0))
        self.kbe3 = context.kbe3(margin, scaler=self.name)
        self.otg = Ruckig(1, self.T)
        self.inp = InputParameter(1)
        self.out = OutputParameter(1)
        self.held = BoundConditioner()
        self.jerk = JerkHold()
        self.x0 = float(context.path.x_start)
        self.reset()

    def reset(self) -> None:
        self.x, self.xdot, self.xddot = self.x0, 0.0, 0.0
        self.held.reset()
        self.jerk.reset()
        self.otg.reset()
        self.behind = 0
        self.unreachable = 0
        self.errors = 0
        self.clipped = 0
        self.jerk_excluded = 0
        self.gave_way = 0
        self.jerk_range = (-_INF, _INF)

    def _update(self, interface, target: tuple[float, float, float]) -> tuple[float, float, float]:
        inp, out = self.inp, self.out
        inp.control_interface = interface
        inp.target_position = [target[0]]
        inp.target_velocity = [target[1]]
        inp.target_acceleration = [target[2]]
        self.otg.update(inp, out)
        return out.new_position[0], out.new_velocity[0], out.new_acceleration[0]

    def _plan(self, target: tuple[float, float, float], lo: float, hi: float, v_min: float, v_max: float,
              j: float) -> tuple[float, float, float] | None:
        """Ruckig's next state toward ``target`` (the fallbacks of the module text), ``None`` where it failed."""
        inp, x, xdot = self.inp, self.x, self.xdot
        inp.current_position = [x]
        inp.current_velocity = [xdot]
        inp.current_acceleration = [self.xddot]
        inp.min_velocity = [v_min]
        inp.max_velocity = [v_max]
        inp.min_acceleration = [lo]
        inp.max_acceleration = [hi]
        inp.max_jerk = [j]
        if target[0] >= x:
            try:
                return self._update(ControlInterface.Position, target)
            except RuckigError:
                self.unreachable += 1
                v_fallback = target[1]
        else:
            if xdot > 0.0:
                self.behind += 1
            v_fallback = v_min  # the target is behind: stop and let r pass
        try:
            return self._update(ControlInterface.Velocity, (x, v_fallback, 0.0))
        except RuckigError:
            self.errors += 1
            return None

    def _toward(self, a_target: float, j_min: float, j_max: float, v_min: float, v_max: float
                ) -> tuple[float, float, float]:
        """The jerk step toward the acceleration ``a_target`` made velocity-safe (:func:`velocity_safe`,
        :func:`step_jerk`, :func:`jerk_step`)."""
        m = max(abs(j_min), abs(j_max))  # the pace where the range gives way (step_jerk)
        a = velocity_safe(a_target, self.xdot, v_min, v_max, -j_min if j_min < 0.0 else m,
                          j_max if j_max > 0.0 else m, self.T)
        jerk = step_jerk(a, self.xddot, j_min, j_max, self.T)
        if not j_min <= jerk <= j_max:
            self.gave_way += 1
        return jerk_step(self.x, self.xdot, self.xddot, jerk, self.T)

    def sample(self, k: int, t: float, q: np.ndarray, qdot: np.ndarray) -> PathSample:
        T, x, xdot, xddot = self.T, self.x, self.xdot, self.xddot
        b = self.kbe3.evaluate(x, xdot, xddot, q, qdot)
        u_min, u_max, v_min, v_max = self.held(b.u_min, b.u_max, b.v_min, b.v_max)
        j_min, j_max = self.jerk(b.j_min, b.j_max)
        self.jerk_range = (j_min, j_max)
        j = symmetric_jerk(j_min, j_max)
        r, rdot, rddot = self.timelaw.evaluate(t)
        infeasible = u_max < u_min
        if infeasible:
            new = self._toward(0.5 * (u_min + u_max), j_min, j_max, v_min, v_max)
        elif not j > 0.0:  # the jerk range excludes zero, or is empty
            self.jerk_excluded += 1
            new = self._toward(clip(xddot, u_min, u_max), j_min, j_max, v_min, v_max)
        else:
            target = ruckig_target(r, rdot, rddot, u_min, u_max, v_min, v_max)
            lo, hi = widen_to_zero(u_min, u_max)
            new = self._plan(target, lo, hi, v_min, v_max, j)
            if new is None:
                new = self._toward(clip((target[1] - xdot) / T, u_min, u_max), j_min, j_max, v_min, v_max)
            elif not u_min <= new[2] <= u_max:
                self.clipped += 1
                new = self._toward(clip(new[2], u_min, u_max), j_min, j_max, v_min, v_max)
        if new[1] < 0.0:  # Ruckig's braking can undershoot xdot = 0 (its jerk limit): the path does not go back
            new = (max(new[0], x), 0.0, new[2])
        self.x, self.xdot, self.xddot = new
        bounds = Bounds(b.u_min, b.u_max, b.v_min, b.v_max)
        return PathSample(x, xdot, xddot, r, rdot, bounds, infeasible, self.kbe3.terms())
