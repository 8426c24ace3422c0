"""Joint-space paths ``q_d = Gamma(x)``, eq. (1), with exact ``Gamma'`` and ``Gamma''``.

A path writes ``Gamma(x)``, ``Gamma'(x)``, ``Gamma''(x)`` into one preallocated
``(3, n)`` array, so that the control loop makes no temporaries; eqs. (3)-(4)
then give ``qdot_d = Gamma' xdot`` and ``qddot_d = Gamma'' xdot^2 + Gamma' xddot``.

Third-order scaling (the path jerk as input) also needs ``Gamma'''``, for the joint jerk
``qdddot_d = Gamma' xdddot + 3 Gamma'' xdot xddot + Gamma''' xdot^3``: a path kind declares how far
it goes in ``derivatives`` (2 when absent) and, from 3, writes the four rows with ``evaluate3``
(:class:`GeometricPath3`); :func:`require_derivatives` refuses a path that stops short, naming its kind.
"""

from __future__ import annotations

import bisect
import math
from typing import Any, Protocol, Sequence

import numpy as np
from scipy.interpolate import CubicSpline

from atls.core.errors import AtlsError, ParamError
from atls.core.registry import Registry

__all__ = ["GeometricPath", "GeometricPath3", "Path", "Ellipse", "JointSpline", "joint_reference", "points_along",
           "KINDS", "MissingDerivatives", "derivatives_of", "require_derivatives"]


class GeometricPath(Protocol):
    """``Gamma: [x_start, x_end] -> R^n`` (a geometric path; not a file path).

    A kind may declare ``derivatives: int``, the highest derivative of ``Gamma`` it provides (2 when
    the attribute is absent: ``evaluate``'s rows); one that declares 3 is a :class:`GeometricPath3`
    and has ``evaluate3`` too (:func:`derivatives_of`, :func:`require_derivatives`)."""

    n: int
    x_start: float
    x_end: float

    def evaluate(self, x: float, out: np.ndarray) -> np.ndarray:
        """Write ``[Gamma(x), Gamma'(x), Gamma''(x)]`` into ``out`` (shape ``(3, n)``)."""
        ...


class GeometricPath3(GeometricPath, Protocol):
    """A path that provides ``Gamma'''`` too (``derivatives >= 3``), for the joint jerk of
    third-order scaling."""

    derivatives: int

    def evaluate3(self, x: float, out: np.ndarray) -> np.ndarray:
        """Write ``[Gamma(x), Gamma'(x), Gamma''(x), Gamma'''(x)]`` into ``out`` (shape ``(4, n)``) and return
        it; the first three rows are :meth:`evaluate`'s, bit for bit."""
        ...


def _primes(order: int) -> str:
    """``Gamma`` with ``order`` primes: the name of the derivative ``order``."""
    return "Gamma" + "'" * order


class MissingDerivatives(AtlsError, ValueError):
    """A path kind that does not provide a derivative of ``Gamma`` its use needs: ``kind`` names the kind,
    ``provides`` is its highest derivative, ``needs`` the one asked for (an atls error: the command
    prints it, exit 2)."""

    def __init__(self, kind: str, provides: int, needs: int, needed_by: str) -> None:
        self.kind, self.provides, self.needs = kind, provides, needs
        super().__init__(f"path kind {kind!r} provides derivatives up to {provides}; {needed_by} needs "
                         f"{_primes(needs)} (a kind declares `derivatives = {needs}` and an `evaluate{needs}(x, out)` "
                         f"writing [Gamma, ..., {_primes(needs)}] into out of shape ({needs + 1}, n))")


def derivatives_of(path: GeometricPath) -> int:
    """The highest derivative of ``Gamma`` that ``path`` provides: its ``derivatives`` attribute, 2 when it
    declares none (``evaluate``'s ``Gamma``, ``Gamma'``, ``Gamma''``)."""
    return int(getattr(path, "derivatives", 2))


def require_derivatives(path: GeometricPath, order: int, kind_name: str | None = None,
                        needed_by: str = "its use") -> None:
    """Refuse a ``path`` that does not provide ``Gamma`` up to the derivative ``order`` (2 or 3) with a
    :class:`MissingDerivatives` naming the path kind ``kind_name`` (the name a config gives it; the
    path's class name when ``None``) and ``needed_by`` (who needs it: ``"the scaler 'atls3'"``).
    A kind that declares 3 without an ``evaluate3`` provides 2."""
    have = derivatives_of(path)
    if have >= 3 and not callable(getattr(path, "evaluate3", None)):
        have = 2
    if have < order:
        raise MissingDerivatives(kind_name or type(path).__name__, have, order, needed_by)


Path = GeometricPath
"""Deprecated alias of :class:`GeometricPath` (it shadowed :class:`pathlib.Path`); kept for one release."""


class Ellipse:
    """``Gamma(x) = c + a cos x + b sin x``: an ellipse in the joint space of n joints.

    ``Gamma' = -a sin x + b cos x``, ``Gamma'' = -a cos x - b sin x``,
    ``Gamma''' = a sin x - b cos x = -Gamma'``.  The paper's path (Sec. IV) is
    ``c = [0.4, 0]``, ``a = [-0.4, 0]``, ``b = [0, 0.8]`` on ``x in [0, 2 pi]``.
    The formula holds for every x: a scaler that overshoots ``x_end`` while braking
    (the filter cannot go back, ``xdot >= 0``) keeps the robot on the ellipse.
    """

    unit = "rad"
    """x is an angle."""
    derivatives = 3
    """``Gamma'''`` too (:meth:`evaluate3`)."""

    def __init__(self, center: Sequence[float], cos: Sequence[float], sin: Sequence[float], x_start: float = 0.0,
                 x_end: float = 2 * math.pi) -> None:
        vectors = {name: vector(name, v) for name, v in (("center", center), ("cos", cos), ("sin", sin))}
        sizes = {name: v.size for name, v in vectors.items()}
        if len(set(sizes.values())) > 1:
            odd = odd_one_out(sizes)
            raise ParamError(odd, f"has {sizes[odd]} entries, " + ", ".join(
                f"{k} {n}" for k, n in sizes.items() if k != odd) + ": center, cos and sin need one entry per joint")
        check_x_range(x_start, x_end)
        c, a, b = vectors["center"], vectors["cos"], vectors["sin"]
        self.n = c.size
        self.x_start = float(x_start)
        self.x_end = float(x_end)
        self.center, self.cos, self.sin = c, a, b
        # [Gamma; Gamma'; Gamma''] = W(x) @ M with M = [c; a; b]: one matmul per sample.
        self._m = np.vstack([c, a, b])
        self._w = np.zeros((3, 3))
        self._w[0, 0] = 1.0

    def evaluate(self, x: float, out: np.ndarray) -> np.ndarray:
        """Write ``[Gamma(x), Gamma'(x), Gamma''(x)]`` at the angle ``x`` [rad] into ``out`` (shape
        ``(3, n)``, joint units) and return it."""
        cx, sx = math.cos(x), math.sin(x)
        w = self._w
        w[0, 1] = cx
        w[0, 2] = sx
        w[1, 1] = -sx
        w[1, 2] = cx
        w[2, 1] = -cx
        w[2, 2] = -sx
        return np.matmul(w, self._m, out=out)

    def evaluate3(self, x: float, out: np.ndarray) -> np.ndarray:
        """Write ``[Gamma(x), Gamma'(x), Gamma''(x), Gamma'''(x)]`` at the angle ``x`` [rad] into ``out`` (shape
        ``(4, n)``) and return it: :meth:`evaluate`'s rows (the same bits), then ``Gamma''' = -Gamma'``."""
        self.evaluate(x, out[:3])
        np.negative(out[1], out=out[3])
        return out


def vector(name: str, v: Any) -> np.ndarray:
    """Parameter ``name`` as a vector of floats; a :class:`~atls.experiment.config.ParamError` naming it when it
    is not a flat list of numbers."""
    try:
        out = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ParamError(name, f"must be a list of numbers, got {v!r}") from None
    if out.ndim != 1 or out.size == 0:
        raise ParamError(name, f"must be a non-empty list of numbers, got {v!r}")
    return out


def odd_one_out(sizes: dict[str, int]) -> str:
    """The parameter whose size differs from the others' (the first when no size is shared)."""
    names = list(sizes)
    return next((k for k in names if sum(n == sizes[k] for n in sizes.values()) == 1
                 and len(set(sizes.values()) - {sizes[k]}) == 1), names[0])


def check_x_range(x_start: float, x_end: float) -> None:
    """``x_end > x_start``, else a ValueError naming both (a relation of two keys: the error is the
    section's)."""
    if not x_end > x_start:
        raise ValueError(f"x_end ({x_end}) must be greater than x_start ({x_start})")


def joint_reference(
    path: GeometricPath, x: float, xdot: float, xddot: float, g: np.ndarray, out: np.ndarray
) -> np.ndarray:
    """``out = [q_d, qdot_d, qddot_d]`` (joint units, /s, /s^2) by eqs. (1), (3), (4) at the path state
    ``x``, ``xdot``, ``xddot`` [path units, /s, /s^2], from ``g = path.evaluate(x)`` (``g`` is written,
    shape ``(3, n)``); returns ``out``."""
    path.evaluate(x, g)
    np.copyto(out[0], g[0])
    np.multiply(g[1], xdot, out=out[1])
    np.multiply(g[2], xdot * xdot, out=out[2])
    out[2] += g[1] * xddot
    return out


def points_along(path: GeometricPath, points: int) -> np.ndarray:
    """``Gamma(x)`` of ``path`` at ``points`` values of x evenly from ``x_start`` to ``x_end``: shape
    ``(points, n)`` [joint units]."""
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
    are exact (``Gamma'''`` is piecewise constant: ``6 c_i``, c_i the cubic coefficient of piece i);
    past the ends it continues with its end polynomials.
    """

    derivatives = 3
    """``Gamma'''`` too (:meth:`evaluate3`)."""

    def __init__(self, waypoints: Sequence[Sequence[float]], x_end: float = 1.0, bc: str = "clamped",
                 x_start: float = 0.0) -> None:
        w = waypoint_matrix(waypoints)
        check_x_range(x_start, x_end)
        if bc not in ("clamped", "natural", "not-a-knot"):
            raise ParamError("bc", f"must be 'clamped', 'natural' or 'not-a-knot', got {bc!r}")
        if bc == "not-a-knot" and w.shape[0] < 4:
            bc = "natural"
        self.n = w.shape[1]
        self.x_start, self.x_end = float(x_start), float(x_end)
        self.waypoints = w
        self.knots = np.linspace(self.x_start, self.x_end, w.shape[0])
        sp = CubicSpline(self.knots, w, bc_type=bc, axis=0)
        # sp.c[j, i, :] multiplies (x - knot_i)^(3-j): keep per segment a (4, n) block
        self._c = np.ascontiguousarray(np.transpose(sp.c, (1, 0, 2)))
        self._third = 6.0 * self._c[:, 0, :]  # Gamma''' of each piece, once: evaluate3 copies a row
        self._breaks = self.knots.tolist()
        self._w = np.zeros((3, 4))
        self._w[0, 3] = 1.0
        self._w[1, 2] = 1.0
        self._w[2, 1] = 2.0

    def evaluate(self, x: float, out: np.ndarray) -> np.ndarray:
        """Write ``[Gamma(x), Gamma'(x), Gamma''(x)]`` at ``x`` [path units] into ``out`` (shape
        ``(3, n)``, joint units) and return it; past the ends the end pieces go on."""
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

    def evaluate3(self, x: float, out: np.ndarray) -> np.ndarray:
        """Write ``[Gamma(x), Gamma'(x), Gamma''(x), Gamma'''(x)]`` at ``x`` [path units] into ``out`` (shape
        ``(4, n)``) and return it: :meth:`evaluate`'s rows (the same bits), then the piece's constant
        ``Gamma''' = 6 c_i`` (an end piece's past the ends)."""
        self.evaluate(x, out[:3])
        b = self._breaks
        i = bisect.bisect_right(b, x) - 1  # the piece evaluate used
        i = 0 if i < 0 else (len(b) - 2 if i > len(b) - 2 else i)
        np.copyto(out[3], self._third[i])
        return out



def waypoint_matrix(waypoints: Any) -> np.ndarray:
    """The waypoints as an ``(m, n)`` array, ``m >= 2``; a :class:`~atls.experiment.config.ParamError` on
    ``waypoints`` for anything else (a ragged list: waypoints of different lengths)."""
    rows = waypoints if isinstance(waypoints, (list, tuple, np.ndarray)) else None
    if rows is not None and len(rows) and all(np.ndim(r) == 1 for r in rows):
        lengths = [len(r) for r in rows]
        if len(set(lengths)) > 1:
            i = next(i for i, n in enumerate(lengths) if n != lengths[0])
            raise ParamError("waypoints", f"waypoint {i} has {lengths[i]} joints, waypoint 0 has {lengths[0]}: every "
                             "waypoint needs one entry per joint")
    try:
        w = np.asarray(waypoints, dtype=float)
    except (TypeError, ValueError):
        w = None
    if w is None or w.ndim != 2 or w.shape[0] < 2 or w.shape[1] == 0:
        raise ParamError("waypoints", f"must be a list of at least two joint vectors, got {waypoints!r}")
    return w


def _builtin_kinds(registry: Registry) -> None:
    registry.add("ellipse", Ellipse)
    registry.add("joint_spline", JointSpline)
    registry.add_lazy("task_ellipse", "atls.sim.taskpaths:TaskEllipse")
    registry.add_lazy("task_line", "atls.sim.taskpaths:TaskLine")


KINDS = Registry("path kind", "atls.core.paths", _builtin_kinds)
"""Path kinds by name: the built-ins, ``atls.core.paths`` entry points, ``module:attribute`` references.
A kind is a class whose constructor's parameters are the ``[path]`` keys; one with
``needs_robot = True`` also gets the robot as ``robot``."""
