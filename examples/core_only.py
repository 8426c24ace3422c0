"""The paper's algorithm without any simulator: the ATLS filter (17)-(31) closing the loop with the
KBE (9)-(15) on a robot whose dynamics you give yourself.

``atls.core`` needs numpy and scipy only: this script runs in an environment that holds nothing
else but the atls wheel (installed with ``pip install --no-deps``), and checks that no simulator
was loaded.  The robot is a two-joint point mass, H = diag(2, 3) kg, without gravity or friction,
on the straight path from (0, 0) to (1, 0.5) m; torques within +-6 N, joint speeds within +-1.5 m/s.
On a straight path the bounds (13), (15) do not change along it, and the filter reaches the end
dead-beat, in the least number of samples.
"""

from __future__ import annotations

import sys

import numpy as np

from atls.core.bounds import KBE
from atls.core.dynamics import Limits
from atls.core.filter import ATLSFilter
from atls.core.paths import JointSpline

T = 1e-3  # the sample time [s]


class PointMass:
    """The two calls the KBE makes of a robot's dynamics (:class:`atls.core.dynamics.Dynamics`)."""

    H = np.array([2.0, 3.0])  # kg

    def tau(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Inverse dynamics ``H a + c(q, v) + g(q)`` [N]: no Coriolis, no gravity here."""
        return self.H * a

    def inertia_times(self, q: np.ndarray, a: np.ndarray) -> np.ndarray:
        """``H(q) a`` [N]."""
        return self.H * a


def main() -> int:
    path = JointSpline([[0.0, 0.0], [1.0, 0.5]], x_end=1.0, bc="natural")  # Gamma(x): two knots, a line
    limits = Limits(np.full(2, -6.0), np.full(2, 6.0), np.full(2, -1.5), np.full(2, 1.5))
    kbe = KBE(PointMass(), path, limits, kp=np.zeros(2), kv=np.zeros(2))
    f = ATLSFilter(T)
    g = np.zeros((3, 2))
    worst_tau = worst_v = 0.0
    for k in range(5000):
        x, xdot = f.state
        path.evaluate(x, g)  # Gamma, Gamma', Gamma'' at x
        bounds = kbe.evaluate(x, xdot, g[0].copy(), g[1] * xdot)  # the robot on the path: no tracking error
        s = f.step(path.x_end, 0.0, bounds)  # r = the path's end, at rest: the fastest move there
        tau = PointMass.H * (g[1] * s.xddot + g[2] * xdot * xdot)
        worst_tau = max(worst_tau, float(np.max(np.abs(tau))))
        worst_v = max(worst_v, float(np.max(np.abs(g[1] * s.xdot))))
        if abs(s.x - path.x_end) <= 1e-12 and s.xdot == 0.0:
            print(f"reached the end of the path after {k} samples ({k * T:.3f} s)")
            break
    else:
        print("did not reach the end of the path")
        return 1
    print(f"largest torque {worst_tau:.4f} N (bound 6), largest joint speed {worst_v:.4f} m/s (bound 1.5)")
    heavy = sorted(m for m in ("mujoco", "pinocchio", "rerun", "matplotlib", "pyarrow", "pandas") if m in sys.modules)
    print(f"simulators and plotting loaded: {heavy or 'none'}")
    return 0 if worst_tau <= 6.0 * (1 + 1e-9) and not heavy else 1


if __name__ == "__main__":
    sys.exit(main())
