"""Joint-space paths ``q_d = Gamma(x)``, eq. (1), with exact ``Gamma'`` and ``Gamma''``.

A path writes ``Gamma(x)``, ``Gamma'(x)``, ``Gamma''(x)`` into one preallocated
``(3, n)`` array, so that the control loop makes no temporaries; eqs. (3)-(4)
then give ``qdot_d = Gamma' xdot`` and ``qddot_d = Gamma'' xdot^2 + Gamma' xddot``.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

__all__ = ["Path", "Ellipse", "joint_reference"]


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
