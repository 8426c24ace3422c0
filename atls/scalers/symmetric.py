"""The earlier, symmetric filter (Zanasi, Guarino Lo Bianco, Tonielli, Automatica 36(3), 2000;
the paper's ref. [16]) driven by the KBE, fed with the symmetric acceleration bound
``U = min(|U^-|, U^+)`` of each cycle: what the asymmetric design of the ATLS filter gains.

What is implemented, and why
----------------------------
The published text of [16] is not available here.  What the paper says of it
(Sec. I and III) is that it is a discrete-time variable-structure filter of
the same family, minimum-time and dead-beat, able to handle only *symmetric*
acceleration bounds.  The law implemented is therefore the symmetric
specialisation of the sliding-mode law (18)-(30), written out in its own
(simpler) form rather than by calling :func:`atls.filter.control_law` with
``U^- = -U^+``:

* ``z = (y/T + ydot/2) / (T U)``, ``zdot = ydot / (T U)``  (the normalised error,
  the form (25) and (29) take when ``|alpha| = |beta| = U``; the second branch of
  (29) loses its ``(alpha + beta)`` term);
* the velocity bounds enter, as in (20)-(23), through the transformed bounds
  ``z^+``, ``z^-`` computed with ``U^- = -U``, ``U^+ = U``, and
  ``gamma = sat(z; z^+, z^-)`` (26);
* ``m = floor((1 + sqrt(1 + 8 |gamma|)) / 2)`` (27),
  ``sigma = zdot + gamma / m + (m - 1)/2 sgn(gamma)`` ((19), (28));
* ``u = -U sat(sigma)`` (18) with ``sat`` clipping to [-1, 1];
* the state update is (17) and ``rdot`` is saturated by (31).

For ``U^- = -U^+`` this is exactly the ATLS law C (tests/test_peers.py checks it
sample by sample), so the only difference measured by ``atls compare`` is the
one the issue asks for: the acceleration range each cycle is cut to its
largest symmetric sub-range.  The velocity range is kept as the KBE gives it,
``[0, xdot^+]`` (the velocity bounds of the filter already enter relative to
``rdot``, so they need not be symmetric).

Degenerate bounds are conditioned as the ATLS filter conditions them (module
docstring of :mod:`atls.filter`), by :class:`HeldBounds` and :func:`infeasible_input`,
which the other peers reuse: a NaN bound keeps its previous value, infinite
acceleration bounds are capped at ``ACCEL_CAP``, an empty velocity range is
raised to ``v_min``; an empty acceleration range (``U^+ < U^-``) gives the
midpoint, kept inside the velocity range.  A range that excludes zero
(``U^+ <= 0`` or ``U^- >= 0``) has no symmetric sub-range: ``U`` is then
``ZERO_MARGIN`` times the range's magnitude and the output is clipped back
into ``[U^-, U^+]``, which is the ATLS filter's own treatment of that case.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple


from atls.filter import ACCEL_CAP, ZERO_MARGIN, Bounds
from atls.scalers.atls_filter import ATLSScaler
from atls.scalers import ScalerContext, register

__all__ = ["SymmetricScaler", "SymmetricFilter", "symmetric_law", "HeldBounds", "infeasible_input", "Step"]

_INF = math.inf


class Step(NamedTuple):
    """One sample of a path-space scaler: ``(x_k, xdot_k, u_k)`` and whether ``U^+ < U^-``."""

    x: float
    xdot: float
    xddot: float
    infeasible: bool = False


class HeldBounds:
    """The ATLS filter's conditioning of one sample's bounds, for the peers that use the KBE.

    ``__call__(bounds) -> (u_min, u_max, v_min, v_max)``: NaN keeps the previous
    value (initially ``0, 0, -inf, inf``), acceleration bounds are capped at
    ``+-ACCEL_CAP``, ``v_max < v_min`` becomes ``v_min``.
    """

    __slots__ = ("last",)

    def __init__(self) -> None:
        self.last = Bounds(0.0, 0.0, -_INF, _INF)

    def reset(self) -> None:
        self.last = Bounds(0.0, 0.0, -_INF, _INF)

    def __call__(self, bounds: Bounds) -> tuple[float, float, float, float]:
        last = self.last
        u_min = bounds[0] if bounds[0] == bounds[0] else last[0]
        u_max = bounds[1] if bounds[1] == bounds[1] else last[1]
        v_min = bounds[2] if bounds[2] == bounds[2] else last[2]
        v_max = bounds[3] if bounds[3] == bounds[3] else last[3]
        self.last = Bounds(u_min, u_max, v_min, v_max)
        u_min = -ACCEL_CAP if u_min < -ACCEL_CAP else (ACCEL_CAP if u_min > ACCEL_CAP else u_min)
        u_max = ACCEL_CAP if u_max > ACCEL_CAP else (-ACCEL_CAP if u_max < -ACCEL_CAP else u_max)
        if v_max < v_min:
            v_max = v_min
        return u_min, u_max, v_min, v_max


def infeasible_input(u_min: float, u_max: float, xdot: float, v_min: float, v_max: float, T: float) -> float:
    """The ATLS filter's answer to ``U^+ < U^-``: the midpoint, clipped so that
    ``xdot_{k+1}`` stays in ``[v_min, v_max]``."""
    u = 0.5 * (u_min + u_max)
    lo = (v_min - xdot) / T
    hi = (v_max - xdot) / T
    return lo if u < lo else (hi if u > hi else u)


def symmetric_law(y: float, ydot: float, rdot: float, U: float, v_min: float, v_max: float, T: float) -> float:
    """The symmetric variable-structure law for ``|u| <= U`` (``U > 0``), ``v_min <= xdot <= v_max``.

    ``y = x - r``, ``ydot = xdot - rdot`` with ``rdot`` already saturated by (31).
    Returns ``u`` in ``[-U, U]``.
    """
    TU = T * U
    # (20)-(23) with U^- = -U, U^+ = U: the transformed velocity bounds.
    if v_max == _INF:
        z_plus = -_INF
    else:
        zd = (v_max - rdot) / TU
        c = math.ceil(zd)
        z_plus = -c * (zd - (c - 1) * 0.5)
    if v_min == -_INF:
        z_minus = _INF
    else:
        zd = (v_min - rdot) / TU
        c = math.ceil(-zd)
        z_minus = c * (-zd - (c - 1) * 0.5)
    z = (y / T + ydot * 0.5) / TU
    zdot = ydot / TU
    gamma = z_plus if z < z_plus else (z_minus if z > z_minus else z)  # (26)
    abs_gamma = abs(gamma)
    m = math.floor((1.0 + math.sqrt(1.0 + 8.0 * abs_gamma)) * 0.5)  # (27)
    if gamma > 0.0:
        sigma = zdot + gamma / m + (m - 1) * 0.5
    elif gamma < 0.0:
        sigma = zdot + gamma / m - (m - 1) * 0.5
    else:
        sigma = zdot
    return -U * (1.0 if sigma > 1.0 else (-1.0 if sigma < -1.0 else sigma))  # (18)


class SymmetricFilter:
    """The symmetric filter as a tracker of ``(r, rdot)``: state ``(x, xdot)``, one ``step`` per sample."""

    __slots__ = ("T", "x", "xdot", "held")

    def __init__(self, T: float, x0: float = 0.0) -> None:
        self.T = float(T)
        self.held = HeldBounds()
        self.reset(x0)

    def reset(self, x0: float = 0.0, xdot0: float = 0.0) -> None:
        self.x, self.xdot = float(x0), float(xdot0)
        self.held.reset()

    def step(self, r: float, rdot: float, bounds: Bounds) -> Step:
        T, x, xdot = self.T, self.x, self.xdot
        u_min, u_max, v_min, v_max = self.held(bounds)
        if not (math.isfinite(r) and math.isfinite(rdot)):
            r, rdot = x, 0.0
        rdot = v_max if rdot > v_max else (v_min if rdot < v_min else rdot)  # (31)
        infeasible = False
        if u_min < 0.0 < u_max:
            U = -u_min if -u_min < u_max else u_max  # the symmetric bound min(|U^-|, U^+)
            u = symmetric_law(x - r, xdot - rdot, rdot, U, v_min, v_max, T)
        elif u_min <= u_max:
            U = ZERO_MARGIN * max(abs(u_min), abs(u_max), 1.0)
            u = symmetric_law(x - r, xdot - rdot, rdot, U, v_min, v_max, T)
            u = u_min if u < u_min else (u_max if u > u_max else u)
        else:
            infeasible = True
            u = infeasible_input(u_min, u_max, xdot, v_min, v_max, T)
        self.x = x + T * xdot + 0.5 * T * T * u  # (17)
        self.xdot = xdot + T * u
        return Step(x, xdot, u, infeasible)


@register("symmetric", options={"torque_margin": float})
class SymmetricScaler(ATLSScaler):
    """The ``atls`` scaler with the symmetric filter in place of the asymmetric one:
    KBE bounds at the filter's state, then one step toward r(t) (``torque_margin`` as for ``atls``)."""

    name = "symmetric"

    def __init__(self, context: ScalerContext, options: dict[str, Any]) -> None:
        super().__init__(context, options)
        self.filter = SymmetricFilter(context.T, self.x0)

    def reset(self) -> None:
        self.filter.reset(self.x0)
