"""Task-space paths: an end-effector ellipse or line turned into a joint-space path.

The end-effector path ``p(x)`` (with the start orientation held, or free) is
solved by inverse kinematics with Pinocchio at ``samples`` uniform points of
``[0, x_end]``, each solve warm-started from the previous one so that the
joint path is continuous, and the joint solutions are joined by a cubic spline
in x (:class:`atls.core.paths.JointSpline`).  ``Gamma``, ``Gamma'``, ``Gamma''`` and the
piecewise constant ``Gamma'''`` (``derivatives = 3``, ``evaluate3``, inherited) are the spline's
own, exact derivatives; the end effector leaves ``p(x)``
between the knots by the interpolation error only, which ``max_task_error``
measures.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import pinocchio as pin

from atls.core.errors import ParamError
from atls.core.paths import JointSpline, check_x_range, vector

__all__ = ["TaskEllipse", "TaskLine", "IKError", "solve_ik", "MAX_SAMPLES"]

MAX_SAMPLES = 100_000
"""Most inverse-kinematics points of a task path (each one a solve, about 0.1 ms)."""


class IKError(ValueError):
    """The inverse kinematics did not converge, or left the joint ranges."""


def solve_ik(
    model: pin.Model,
    data: pin.Data,
    frame: int,
    target: pin.SE3,
    q0: np.ndarray,
    hold_orientation: bool,
    tol: float = 1e-10,
    iterations: int = 200,
    damping: float = 1e-6,
) -> np.ndarray:
    """Damped least squares on the frame's error ``log6(T(q)^-1 T*)`` (position only when
    ``hold_orientation`` is False), from ``q0``."""
    q = q0.copy()
    rows = slice(0, 6) if hold_orientation else slice(0, 3)
    for _ in range(iterations):
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacement(model, data, frame)
        current = data.oMf[frame]
        if hold_orientation:
            err = pin.log6(current.actInv(target)).vector
            J = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL)
        else:
            err = target.translation - current.translation
            J = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)
        e = err[rows] if hold_orientation else err
        if np.linalg.norm(e) < tol:
            return q
        Jr = J[rows]
        dq = Jr.T @ np.linalg.solve(Jr @ Jr.T + damping * np.eye(Jr.shape[0]), e)
        q = q + dq
    raise IKError(f"inverse kinematics did not converge (error {np.linalg.norm(e):.3g})")


class _TaskPath(JointSpline):
    """Common part: IK along ``p(x)`` into a joint spline."""

    needs_robot = True
    offset_keys: tuple[str, ...] = ()
    """The parameters that set ``p(x) - p0`` (named when the inverse kinematics fails)."""

    def __init__(self, robot, q_start: Sequence[float], x_end: float, frame: str, orientation: str,
                 samples: int) -> None:
        if orientation not in ("hold", "free"):
            raise ParamError("orientation", f"must be 'hold' or 'free', got {orientation!r}")
        if not 8 <= samples <= MAX_SAMPLES:
            raise ParamError("samples", f"must be in [8, {MAX_SAMPLES}], got {samples}")
        check_x_range(0.0, x_end)
        pm = getattr(robot, "pin_model", robot)  # a Robot, or a Pinocchio model
        if not pm.existFrame(frame):
            raise ParamError("frame", f"the model has no frame {frame!r}")
        q0 = vector("q_start", q_start)
        if q0.shape != (pm.nq,):
            raise ParamError("q_start", f"must have {pm.nq} entries (one per joint), got {q0.size}")
        data = pm.createData()
        fid = pm.getFrameId(frame)
        pin.framesForwardKinematics(pm, data, q0)
        start = data.oMf[fid].copy()
        self.frame = frame
        self.start_pose = start
        self.x_task_end = float(x_end)
        xs = np.linspace(0.0, float(x_end), int(samples))
        hold = orientation == "hold"
        qs = []
        q = q0
        for x in xs:
            target = pin.SE3(start.rotation, start.translation + self.offset(float(x)))
            try:
                q = solve_ik(pm, data, fid, target, q, hold)
            except IKError as exc:
                raise IKError(f"{exc} at x = {x:.4g}, {np.linalg.norm(self.offset(float(x))):.3g} m from the start "
                              f"pose: {self._suspects()} may put the target out of the arm's reach (or move it too far "
                              "between two samples)") from None
            qs.append(q)
        qs = np.array(qs)
        lo, hi = pm.lowerPositionLimit, pm.upperPositionLimit
        bad = np.nonzero((qs < lo - 1e-9) | (qs > hi + 1e-9))
        if bad[0].size:
            i, j = bad[0][0], bad[1][0]
            raise IKError(f"the joint path leaves the range of joint {pm.names[j + 1]} at x = {xs[i]:.4g}")
        if np.max(np.abs(np.diff(qs, axis=0))) > 0.5:
            raise IKError("the IK solution jumps between samples (a singularity or a branch change)")
        super().__init__(qs, x_end=float(x_end), bc="not-a-knot")
        self._pin = (pm, data, fid)

    def _suspects(self) -> str:
        keys = [*self.offset_keys, "q_start"]
        return ", ".join(keys[:-1]) + " or " + keys[-1]

    def offset(self, x: float) -> np.ndarray:
        raise NotImplementedError

    def task_point(self, x: float) -> np.ndarray:
        """The end-effector position the path is meant to follow at x."""
        return self.start_pose.translation + self.offset(x)

    def end_effector(self, q: np.ndarray) -> np.ndarray:
        pm, data, fid = self._pin
        pin.framesForwardKinematics(pm, data, q)
        return data.oMf[fid].translation.copy()

    def max_task_error(self, points: int = 997) -> float:
        """Largest distance between ``FK(Gamma(x))`` and ``p(x)`` over ``points`` values of x."""
        out = np.zeros((3, self.n))
        worst = 0.0
        for x in np.linspace(self.x_start, self.x_end, points):
            self.evaluate(float(x), out)
            worst = max(worst, float(np.linalg.norm(self.end_effector(out[0]) - self.task_point(float(x)))))
        return worst


class TaskEllipse(_TaskPath):
    """End effector on ``p(x) = p0 + a (1 - cos x) + b sin x``, ``x in [0, x_end]``
    (``p0`` the frame's position at ``q_start``), the paper's ellipse in task space."""

    unit = "rad"
    """x is the ellipse's angle."""
    offset_keys = ("a", "b")

    def __init__(self, robot, q_start: Sequence[float], a: Sequence[float], b: Sequence[float],
                 x_end: float = 2 * math.pi, frame: str = "tool", orientation: str = "hold",
                 samples: int = 241) -> None:
        self.a, self.b = _point("a", a), _point("b", b)
        super().__init__(robot, q_start, x_end, frame, orientation, samples)

    def offset(self, x: float) -> np.ndarray:
        return self.a * (1.0 - math.cos(x)) + self.b * math.sin(x)


class TaskLine(_TaskPath):
    """End effector on the segment ``p(x) = p0 + displacement * x / x_end``."""

    offset_keys = ("displacement",)

    def __init__(self, robot, q_start: Sequence[float], displacement: Sequence[float], x_end: float = 1.0,
                 frame: str = "tool", orientation: str = "hold", samples: int = 101) -> None:
        self.displacement = _point("displacement", displacement)
        self._x_end = float(x_end)
        super().__init__(robot, q_start, x_end, frame, orientation, samples)

    def offset(self, x: float) -> np.ndarray:
        return self.displacement * (x / self._x_end)


def _point(name: str, v) -> np.ndarray:
    """Parameter ``name`` as a 3-vector (a displacement in metres); a ParamError naming it else."""
    p = vector(name, v)
    if p.shape != (3,):
        raise ParamError(name, f"must be a 3-vector (x, y, z in metres), got {p.size} entries")
    return p
