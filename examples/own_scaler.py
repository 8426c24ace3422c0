"""A scaler of one's own, benchmarked against the paper's filter and the no-filter baseline.

The scaler: the nominal time-law slowed uniformly, x(t) = r(c t), with c the largest
factor that keeps the nominal motion within the joint-velocity bounds (found once,
offline).  It is honest about nothing else (torques may saturate): the comparison shows
what the paper's online filter gains over such a fixed, conservative slowdown.

    python examples/own_scaler.py [EXPERIMENT]       (default: paper_cartesian)
"""

from __future__ import annotations

import sys

import numpy as np

from atls import api
from atls.core.bounds import velocity_bound
from atls.scalers import Option, PathSample, register


@register("uniform_slowdown", options=(
    Option("margin", float, 0.0, "fraction of the velocity bound kept free", low=0.0, high=1.0, high_open=True),
))
class UniformSlowdown:
    """x(t) = r(c t): the whole time-law played ``c`` times slower, c from the velocity bounds (15)."""

    name = "uniform_slowdown"

    def __init__(self, context, options):
        self.timelaw = context.timelaw
        path, lim = context.path, context.limits
        g = np.zeros((3, path.n))
        worst = 0.0  # the largest rdot / xdot^+(r) along the nominal motion
        for t in np.linspace(0.0, self.timelaw.t_end, 2001):
            r, rdot, _ = self.timelaw.evaluate(float(t))
            path.evaluate(r, g)
            worst = max(worst, rdot / velocity_bound(g[1].tolist(), lim.qdot_min.tolist(), lim.qdot_max.tolist()))
        self.c = min(1.0, (1.0 - options["margin"]) / worst) if worst > 0 else 1.0

    def reset(self) -> None:
        pass

    def sample(self, k, t, q, qdot) -> PathSample:
        c = self.c
        x, xdot, xddot = self.timelaw.evaluate(c * t)
        r, rdot, _ = self.timelaw.evaluate(t)
        return PathSample(x, c * xdot, c * c * xddot, r, rdot)


def main(name: str = "paper_cartesian") -> None:
    experiment = api.load(name)
    comparison = api.compare(experiment, ["none", "atls", "uniform_slowdown"])
    table = comparison.frame()[["e_max", "t_complete", "torque_saturation_s", "torque_excess",
                                "velocity_saturation_s", "compute_us_median"]]
    print(f"{experiment.name}: a scaler of one's own against the paper's filter and no filter")
    print(table.to_string(float_format=lambda v: f"{v:.4g}"))
    slow = comparison.entries[2].result.metrics
    atls = comparison.entries[1].result.metrics
    print(f"uniform_slowdown needs {slow.t_complete:.3f} s and crosses the torque bound for "
          f"{slow.torque_saturation_s:.3f} s; atls completes in {atls.t_complete:.3f} s within every bound.")


if __name__ == "__main__":
    main(*sys.argv[1:2])
