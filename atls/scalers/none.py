"""The no-filter baseline: the controller is driven by Gamma(r(t)) and its analytic derivatives."""

from __future__ import annotations

from typing import Any

import numpy as np

from atls.scalers import PathSample, ScalerContext, register


@register("none")
class NoScaler:
    """``x = r(t)``, ``xdot = rdot(t)``, ``xddot = rddot(t)``: no bounds at all."""

    name = "none"

    def __init__(self, context: ScalerContext, options: dict[str, Any]) -> None:
        self.timelaw = context.timelaw

    def reset(self) -> None:
        pass

    def sample(self, k: int, t: float, q: np.ndarray, qdot: np.ndarray) -> PathSample:
        r, rdot, rddot = self.timelaw.evaluate(t)
        return PathSample(r, rdot, rddot, r, rdot)
