"""The third-order path filter: minimum-time tracking of ``(r, rdot, rddot)`` with the jerk as input.

(Skeleton: the contract the KBE3 and the scalers are written against; the filter itself follows.)
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["Bounds3", "Sample3"]


class Bounds3(NamedTuple):
    """Bounds of one sample: ``u_min <= xddot <= u_max``, ``v_min <= xdot <= v_max``,
    ``j_min <= xdddot <= j_max`` (u for the acceleration as in :class:`atls.core.filter.Bounds`)."""

    u_min: float
    u_max: float
    v_min: float
    v_max: float
    j_min: float
    j_max: float


class Sample3(NamedTuple):
    """The filter output at instant k: ``x_k``, ``xdot_k``, ``xddot_k`` and the jerk ``xdddot_k`` held over
    the sample; ``infeasible`` when the bounds' ranges could not all be met at this step."""

    x: float
    xdot: float
    xddot: float
    xdddot: float
    infeasible: bool = False
