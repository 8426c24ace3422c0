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
(simpler) form rather than by calling :func:`atls.core.filter.control_law` with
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

Everything but the law is the ATLS filter's own, from :mod:`atls.core.pathfilter`:
the bound conditioning (NaN keeps the previous value, and so on), the reference
hold, the midpoint for an empty range (``U^+ < U^-``), the velocity guard and
the double-word state update (17).  A range that excludes zero (``U^+ <= 0`` or
``U^- >= 0``) has no symmetric sub-range: ``U`` is then
:func:`atls.core.pathfilter.zero_margin` and the output is clipped back into
``[U^-, U^+]``, which is the ATLS filter's own treatment of that case.
"""

from __future__ import annotations

import math
from typing import Any

from atls.core.filter import FAR, Bounds, Sample
from atls.core.pathfilter import (BoundConditioner, CompensatedState, PathState, ReferenceHold, StateReadout, clip,
                                  far_input, keep_velocity, midpoint_input, zero_margin)
from atls.scalers import COMPENSATED, TORQUE_MARGIN, ScalerContext, register
from atls.scalers.atls import ATLSScaler

__all__ = ["SymmetricScaler", "SymmetricFilter", "symmetric_law", "Step"]

_INF = math.inf

Step = Sample
"""One sample of the symmetric filter: the ATLS filter's :class:`atls.core.filter.Sample`."""


def symmetric_law(y: float, ydot: float, rdot: float, U: float, v_min: float, v_max: float, T: float) -> float:
    """The symmetric variable-structure law for ``|u| <= U`` (``U > 0``), ``v_min <= xdot <= v_max``.

    ``y = x - r``, ``ydot = xdot - rdot`` with ``rdot`` already saturated by (31).
    Returns ``u`` in ``[-U, U]``.
    """
    if y > FAR or y < -FAR:
        return far_input(y, ydot, rdot, -U, U, v_min, v_max, T)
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


class SymmetricFilter(StateReadout):
    """The symmetric filter as a tracker of ``(r, rdot)``: state ``(x, xdot)``, one ``step`` per sample.

    Only the law and the range it is given differ from :class:`atls.core.filter.PyCore`
    (``compensated`` as there).
    """

    __slots__ = ("T", "state", "ref", "held")

    def __init__(self, T: float, x0: float = 0.0, compensated: bool = True) -> None:
        self.T = float(T)
        self.state = CompensatedState() if compensated else PathState()
        self.ref = ReferenceHold()
        self.held = BoundConditioner()
        self.reset(x0)

    def reset(self, x0: float = 0.0, xdot0: float = 0.0) -> None:
        self.state.reset(float(x0), float(xdot0))
        self.ref.reset()
        self.held.reset()

    def step(self, r: float, rdot: float, bounds: Bounds, /) -> Sample:
        T = self.T
        st = self.state
        x, xdot = st.x, st.xdot
        r, rdot = self.ref(float(r), float(rdot), x, T)
        u_min, u_max, v_min, v_max = self.held(*map(float, bounds))
        rdot = clip(rdot, v_min, v_max)  # (31)
        y, ydot = st.error(r, rdot)
        infeasible = False
        if u_min < 0.0 < u_max:
            U = -u_min if -u_min < u_max else u_max  # the symmetric bound min(|U^-|, U^+)
            u = symmetric_law(y, ydot, rdot, U, v_min, v_max, T)
            u = keep_velocity(u, xdot, rdot, -U, U, v_min, v_max, T)
        elif u_min <= u_max:
            U = zero_margin(u_min, u_max)
            u = clip(symmetric_law(y, ydot, rdot, U, v_min, v_max, T), u_min, u_max)
            u = keep_velocity(u, xdot, rdot, u_min, u_max, v_min, v_max, T)
        else:
            infeasible = True
            u = midpoint_input(u_min, u_max, xdot, v_min, v_max, T)
        st.advance(u, T)  # (17)
        return Sample(x, xdot, u, infeasible)


@register("symmetric", options=(TORQUE_MARGIN, COMPENSATED))
class SymmetricScaler(ATLSScaler):
    """The ``atls`` scaler with the symmetric filter in place of the asymmetric one:
    KBE bounds at the filter's state, then one step toward r(t) (``torque_margin`` as for ``atls``)."""

    name = "symmetric"

    def __init__(self, context: ScalerContext, options: dict[str, Any]) -> None:
        super().__init__(context, options)
        self.filter = SymmetricFilter(context.T, self.x0, compensated=options["compensated"])

    def reset(self) -> None:
        self.filter.reset(self.x0)
