"""The paper's scheme: the KBE (9)-(15) feeding the ATLS filter (17)-(31)."""

from __future__ import annotations

from typing import Any

import numpy as np

from atls.core.filter import ATLSFilter
from atls.scalers import COMPENSATED, TORQUE_MARGIN, PathSample, ScalerContext, register


@register("atls", options=(TORQUE_MARGIN, COMPENSATED))
class ATLSScaler:
    """Each sample: bounds from the KBE at the filter's state, then one filter step toward r(t).

    ``torque_margin`` (default 0, the paper's setting) shrinks the torque range
    that the KBE converts, keeping that fraction for the feedback and noise;
    ``compensated`` (default true) is the filter's (:class:`atls.core.filter.ATLSFilter`).
    """

    name = "atls"

    def __init__(self, context: ScalerContext, options: dict[str, Any]) -> None:
        self.timelaw = context.timelaw
        self.kbe = context.kbe(options["torque_margin"])
        self.x0 = context.path.x_start
        self.filter = ATLSFilter(context.T, x0=self.x0, compensated=options["compensated"])

    def reset(self) -> None:
        self.filter.reset(self.x0, 0.0)

    def sample(self, k: int, t: float, q: np.ndarray, qdot: np.ndarray) -> PathSample:
        f = self.filter
        bounds = self.kbe.evaluate(f.x, f.xdot, q, qdot)
        r, rdot, _ = self.timelaw.evaluate(t)
        s = f.step(r, rdot, bounds)
        return PathSample(s.x, s.xdot, s.xddot, r, rdot, bounds, s.infeasible, self.kbe.terms())
