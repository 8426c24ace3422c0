"""The paper's filter with a look-ahead: ``xdot^+ = min(KBE's xdot^+, v_c(x))``.

The ATLS filter is greedy: it rides ``xdot^+(x)`` as it finds it, and where the
bound falls along the path faster than the torques can slow the path down it
leaves the bound and loses the path (Sec. III's closing remark asks for "an
appropriate reduction of xdot_max").  ``v_c`` is that reduction: the path's
controllable velocity (:mod:`atls.core.lookahead`), computed once when the scaler
is built, from the KBE's own model and limits.  Everything else is the
``atls`` scaler: the KBE (with its own ``torque_margin``, default 0), the
filter, the reference.  Where r asks for no more than ``v_c`` the filter
never meets ``v_c`` and the two scalers give the same motion.

Options
-------
``torque_margin``
    The KBE's, as in ``atls`` (default 0).
``lookahead_margin``
    The fraction of the KBE's torque range that the look-ahead leaves unused,
    for the feedback terms and noise (default
    :data:`atls.core.lookahead.DEFAULT_MARGIN`): ``v_c`` is computed with the
    range shrunk by ``1 - (1 - torque_margin) (1 - lookahead_margin)``, so the
    braking it plans is always that fraction short of what the KBE allows the
    filter at the nominal state.  With 0 the planned braking takes the whole
    range, and any feedback term or noise that narrows the KBE's range makes
    the filter fall behind ``v_c`` (tests/test_lookahead.py shows it on the
    paper's noise case and on the 'too fast' cases).
``lookahead_grid``
    Segments of the look-ahead's grid (default :data:`atls.core.lookahead.DEFAULT_GRID`).
``stop_at_end``
    ``false`` (default): the end is left free (``v_c(x_end) = xdot^+(x_end)``)
    and the filter brakes on r's own end as ``atls`` does, so that the
    look-ahead stays inactive wherever r is feasible; past ``x_end`` if r stops
    more abruptly than the robot can (the paper's (32) does: ``rdot`` drops
    from pi/6 to 0 at 8 s, and ``atls`` ends 0.028 rad past the ellipse's end).
    ``true``: ``v_c`` brings the path to rest at ``x_end``, as the offline
    optimum does (on the paper's experiment the motion then stops at ``x_end``
    about 0.06 s later).

The bound given to the filter
-----------------------------
The filter keeps ``xdot_{k+1} <= xdot^+`` of the bound it is given at sample
k, while ``xdot_{k+1}`` is checked against the bound at ``x_{k+1}``.  Along a
falling ``v_c`` (the look-ahead braking) that lag would cost one sample's fall
of the bound, and near the end of the path (``v_c -> 0``) it would never let x
arrive.  The filter is therefore given the largest
``V <= min(xdot^+(x_k), v_c(x_k))`` with ``V <= v_c(x_k + T (xdot_k + V) / 2)``:
by (17), ``x_k + T (xdot_k + V) / 2`` bounds ``x_{k+1}`` from above when the
filter keeps ``xdot_{k+1} <= V``.  The bound logged (and checked by the
metrics) is the one at the current x, ``min(xdot^+(x_k), v_c(x_k))``.
``precompute_s`` is the time the look-ahead took to compute.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from atls.core.filter import Bounds
from atls.core.lookahead import DEFAULT_GRID, DEFAULT_MARGIN, controllable_velocity
from atls.scalers import COMPENSATED, TORQUE_MARGIN, Option, PathSample, ScalerContext, register
from atls.scalers.atls import ATLSScaler

_BISECTIONS = 40
"""Bisection steps of the look-ahead bound: ``2^-40`` of the bound, far below rounding of x."""


@register("atls_lookahead", options=(
    TORQUE_MARGIN,
    COMPENSATED,
    Option("lookahead_margin", float, DEFAULT_MARGIN, "fraction of the KBE's torque range the look-ahead leaves "
           "unused, for the feedback terms and noise", low=0.0, high=1.0, high_open=True),
    Option("lookahead_grid", int, DEFAULT_GRID, "segments of the look-ahead's grid", low=1),
    Option("stop_at_end", bool, False, "bring the path to rest at x_end (false: the end is left free)"),
))
class ATLSLookaheadScaler(ATLSScaler):
    """The ``atls`` scaler whose velocity bound is capped by the controllable velocity
    (options: see the module text)."""

    name = "atls_lookahead"

    def __init__(self, context: ScalerContext, options: dict[str, Any]) -> None:
        super().__init__(context, options)
        margin = options["lookahead_margin"]
        kbe_margin = options["torque_margin"]
        self.T = context.T
        self.lookahead_margin = margin
        self.profile = controllable_velocity(
            context.dynamics, context.path, context.limits,
            margin=1.0 - (1.0 - kbe_margin) * (1.0 - margin), n_grid=options["lookahead_grid"],
            v_end=0.0 if options["stop_at_end"] else math.inf,
        )
        self.precompute_s = self.profile.seconds

    def sample(self, k: int, t: float, q: np.ndarray, qdot: np.ndarray) -> PathSample:
        f = self.filter
        x, xdot = f.x, f.xdot
        b = self.kbe.evaluate(x, xdot, q, qdot)
        vc = self.profile
        v_here = min(b.v_max, vc(x))
        given = Bounds(b.u_min, b.u_max, b.v_min, self._ahead(x, xdot, v_here))
        r, rdot, _ = self.timelaw.evaluate(t)
        s = f.step(r, rdot, given)
        logged = Bounds(b.u_min, b.u_max, b.v_min, v_here)
        return PathSample(s.x, s.xdot, s.xddot, r, rdot, logged, s.infeasible, self.kbe.terms())

    def _ahead(self, x: float, xdot: float, v_here: float) -> float:
        """The largest ``V <= v_here`` with ``V <= v_c(x + T (xdot + V) / 2)``.

        A filter step that keeps ``xdot_{k+1} <= V`` ends at
        ``x_{k+1} = x + T (xdot + xdot_{k+1}) / 2 <= x + T (xdot + V) / 2``, so where
        ``v_c`` falls this ``V`` keeps ``xdot_{k+1} <= v_c(x_{k+1})``.  ``V = 0`` always
        qualifies; the largest one is found by bisection (only where ``v_c`` falls
        within the step), which near the end of the path lands the motion there.
        """
        vc = self.profile
        half_t = 0.5 * self.T
        if not v_here < math.inf:  # no bound (nowhere on a path with finite caps)
            return v_here
        if vc(x + half_t * (xdot + v_here)) >= v_here:
            return v_here
        lo, hi = 0.0, v_here
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            if vc(x + half_t * (xdot + mid)) >= mid:
                lo = mid
            else:
                hi = mid
        return lo
