"""Joint-space paths ``q_d = Gamma(x)``, eq. (1), with exact ``Gamma'`` and ``Gamma''``.

A path writes ``Gamma(x)``, ``Gamma'(x)``, ``Gamma''(x)`` into one preallocated
``(3, n)`` array, so that the control loop makes no temporaries; eqs. (3)-(4)
then give ``qdot_d = Gamma' xdot`` and ``qddot_d = Gamma'' xdot^2 + Gamma' xddot``.
"""

from __future__ import annotations

import bisect
import math
from typing import Protocol

import numpy as np

from atls.registry import Registry

__all__ = ["Path", "Ellipse", "JointSpline", "joint_reference", "points_along", "KINDS"]


class Path(Protocol):
    """``Gamma: [x_start, x_end] -> R^n``."""

    n: int
    x_start: float
    x_end: float

    def evaluate(self, x: float, out: np.ndarray) -> np.ndarray:
        """Write ``[Gamma(x), Gamma'(x), Gamma''(x)]`` into ``out`` (shape ``(3, n)``)."""
        ...


class Ellipse:
    """``Gamma(x) = c + a cos x + b sin x``: an ellipse in the joint space of n joints.

    ``Gamma' = -a sin x + b cos x``, ``Gamma'' = -a cos x - b sin x``.  The
    paper's path (Sec. IV) is ``c = [0.4, 0]``, ``a = [-0.4, 0]``, ``b = [0, 0.8]``
    on ``x in [0, 2 pi]``.  The formula holds for every x: a scaler that
    overshoots ``x_end`` while braking (the filter cannot go back, ``xdot >= 0``)
    keeps the robot on the ellipse.
    """

    unit = "rad"
    """x is an angle."""

    def __init__(self, center, cos, sin, x_start: float = 0.0, x_end: float = 2 * math.pi) -> None:
        c = np.asarray(center, dtype=float)
        a = np.asarray(cos, dtype=float)
        b = np.asarray(sin, dtype=float)
        if not (c.shape == a.shape == b.shape) or c.ndim != 1:
            raise ValueError("center, cos and sin must be vectors of one length")
        if not x_end > x_start:
            raise ValueError(f"x_end ({x_end}) must be greater than x_start ({x_start})")
        self.n = c.size
        self.x_start = float(x_start)
        self.x_end = float(x_end)
        self.center, self.cos, self.sin = c, a, b
        # [Gamma; Gamma'; Gamma''] = W(x) @ M with M = [c; a; b]: one matmul per sample.
        self._m = np.vstack([c, a, b])
        self._w = np.zeros((3, 3))
        self._w[0, 0] = 1.0

    def evaluate(self, x: float, out: np.ndarray) -> np.ndarray:
        cx, sx = math.cos(x), math.sin(x)
        w = self._w
        w[0, 1] = cx
        w[0, 2] = sx
        w[1, 1] = -sx
        w[1, 2] = cx
        w[2, 1] = -cx
        w[2, 2] = -sx
        return np.matmul(w, self._m, out=out)


def joint_reference(
    path: Path, x: float, xdot: float, xddot: float, g: np.ndarray, out: np.ndarray
) -> np.ndarray:
    """``out = [q_d, qdot_d, qddot_d]`` by eqs. (1), (3), (4), from ``g = path.evaluate(x)``."""
    path.evaluate(x, g)
    np.copyto(out[0], g[0])
    np.multiply(g[1], xdot, out=out[1])
    np.multiply(g[2], xdot * xdot, out=out[2])
    out[2] += g[1] * xddot
    return out


def points_along(path: Path, points: int) -> np.ndarray:
    """``Gamma(x)`` at ``points`` values of x evenly from ``x_start`` to ``x_end``: shape ``(points, n)``."""
    g = np.zeros((3, path.n))
    out = np.empty((points, path.n))
    for i, x in enumerate(np.linspace(path.x_start, path.x_end, points)):
        path.evaluate(float(x), g)
        out[i] = g[0]
    return out


class JointSpline:
    """A smooth joint-space path through waypoints: a cubic spline in x, eq. (1).

    ``waypoints`` is ``(m, n)``; the knots are uniform, ``x_i = x_end i / (m - 1)``.
    ``bc`` is the spline's end condition: ``"clamped"`` (``Gamma' = 0`` at both
    ends, so the path starts and ends at rest and ``xdot^+ = inf`` there),
    ``"natural"`` or ``"not-a-knot"``.  The piecewise cubic's own derivatives
    are exact; past the ends it continues with its end polynomials.
    """

    def __init__(self, waypoints, x_end: float = 1.0, bc: str = "clamped", x_start: float = 0.0) -> None:
        from scipy.interpolate import CubicSpline

        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[0] < 2:
            raise ValueError("waypoints must be a list of at least two joint vectors")
        if not x_end > x_start:
            raise ValueError(f"x_end ({x_end}) must be greater than x_start ({x_start})")
        if bc not in ("clamped", "natural", "not-a-knot"):
            raise ValueError(f"bc must be 'clamped', 'natural' or 'not-a-knot', got {bc!r}")
        if bc == "not-a-knot" and w.shape[0] < 4:
            bc = "natural"
        self.n = w.shape[1]
        self.x_start, self.x_end = float(x_start), float(x_end)
        self.waypoints = w
        self.knots = np.linspace(self.x_start, self.x_end, w.shape[0])
        sp = CubicSpline(self.knots, w, bc_type=bc, axis=0)
        # sp.c[j, i, :] multiplies (x - knot_i)^(3-j): keep per segment a (4, n) block
        self._c = np.ascontiguousarray(np.transpose(sp.c, (1, 0, 2)))
        self._breaks = self.knots.tolist()
        self._w = np.zeros((3, 4))
        self._w[0, 3] = 1.0
        self._w[1, 2] = 1.0
        self._w[2, 1] = 2.0

    def evaluate(self, x: float, out: np.ndarray) -> np.ndarray:
        b = self._breaks
        i = bisect.bisect_right(b, x) - 1
        i = 0 if i < 0 else (len(b) - 2 if i > len(b) - 2 else i)
        d = x - b[i]
        w = self._w
        w[0, 0] = d * d * d
        w[0, 1] = d * d
        w[0, 2] = d
        w[1, 0] = 3.0 * d * d
        w[1, 1] = 2.0 * d
        w[2, 0] = 6.0 * d
        return np.matmul(w, self._c[i], out=out)


def _builtin_kinds(registry: Registry) -> None:
    registry.add("ellipse", Ellipse)
    registry.add("joint_spline", JointSpline)
    registry.add_lazy("task_ellipse", "atls.taskpaths:TaskEllipse")
    registry.add_lazy("task_line", "atls.taskpaths:TaskLine")


KINDS = Registry("path kind", "atls.paths", _builtin_kinds)
"""Path kinds by name: the built-ins, ``atls.paths`` entry points, ``module:attribute`` references.
A kind is a class whose constructor's parameters are the ``[path]`` keys; one with
``needs_robot = True`` also gets the robot as ``robot``."""
