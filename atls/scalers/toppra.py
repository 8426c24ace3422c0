"""The time-optimal parameterization of the path (TOPP-RA, PyPI ``toppra``), played back: the lower bound.

Computed offline, once, in the constructor: the fastest rest-to-rest motion
``x(t)`` along ``Gamma`` under the same torque bounds (6) and joint-velocity
bounds (7) that the KBE converts online.  The robot dynamics (5) along the path
are, with ``s = x``,

    tau(s) = a(s) sddot + b(s) sdot^2 + f(s) sdot + g(s),
    a = H(Gamma) Gamma',  b = H(Gamma) Gamma'' + c(Gamma, Gamma'),
    f = F Gamma',  g = g(Gamma)

(``a``, ``b``, ``g`` by Pinocchio's RNEA without friction, as in eqs. (10)-(11)).
The viscous friction ``f sdot`` is linear in ``sdot``, which TOPP-RA's
canonical form ``a u + b x + c`` (``u = sddot``, ``x = sdot^2``) cannot hold
(toppra's own ``JointTorqueConstraint`` folds it into ``b``, which is exact
only at ``sdot = 1``).  It is handled by a fixed-point iteration: TOPP-RA is
solved with ``c = g + f sdot_prev(s)``, ``sdot_prev`` the previous solution
(first: no friction), until ``sdot`` changes by less than ``tol``; at the fixed
point ``c`` is the true friction of the final profile.  The torque constraint
uses toppra's interpolation discretization (each stage's acceleration checked
at both ends of its segment).  :attr:`TimeOptimalProfile.torque_excess` is the
largest torque beyond (6) of the final profile, friction included, at both ends
of every segment (0 when it holds).

Playback: the profile has a constant ``sddot`` per segment (toppra's
``ParametrizeConstAccel``), so ``x(t)``, ``xdot(t)``, ``xddot(t)`` are exact
piecewise quadratics in t; after the end, ``x = x_end`` at rest.  The sample
also carries the KBE's bounds at the played state (for the log: the bounds
are not used) and its computed-torque terms, which the controller reuses.
``precompute_s`` is the wall-clock time of the offline computation.
"""

from __future__ import annotations

import bisect
import functools
import importlib.util
import math
import time
from typing import Any

import numpy as np

from atls.core.bounds import shrunk_torque_range
from atls.core.dynamics import Limits
from atls.core.lookahead import PathDynamics, path_dynamics
from atls.core.paths import GeometricPath
from atls.scalers import TORQUE_MARGIN, Option, PathSample, ScalerContext, register
from atls.sim.robots import InverseDynamics

__all__ = ["ToppraScaler", "PlayedBack", "TimeOptimalProfile", "time_optimal_profile"]


if importlib.util.find_spec("toppra") is None:  # reported by the registry as unavailable, as an import would be
    raise ModuleNotFoundError("No module named 'toppra'", name="toppra")


@functools.cache
def _toppra():
    """toppra, imported on first use (it costs about a second: it imports matplotlib), and the two
    classes that adapt our path and torque constraint to it: ``(toppra, ToppraPath, TorqueConstraint)``."""
    import toppra
    from toppra.constraint import DiscretizationType, LinearConstraint
    from toppra.constraint.linear_constraint import canlinear_colloc_to_interpolate
    from toppra.interpolator import AbstractGeometricPath

    class ToppraPath(AbstractGeometricPath):
        """Our :class:`atls.core.paths.GeometricPath` seen by toppra (exact derivatives, evaluated point by point)."""

        def __init__(self, path: GeometricPath) -> None:
            self.path = path
            self._g = np.zeros((3, path.n))

        def __call__(self, path_positions, order: int = 0) -> np.ndarray:
            s = np.asarray(path_positions, dtype=float)
            flat = np.atleast_1d(s)
            out = np.empty((flat.size, self.path.n))
            for i, si in enumerate(flat):
                out[i] = self.path.evaluate(float(si), self._g)[order]
            return out[0] if s.ndim == 0 else out

        @property
        def dof(self) -> int:
            return self.path.n

        @property
        def path_interval(self) -> np.ndarray:
            return np.array([self.path.x_start, self.path.x_end])

    class TorqueConstraint(LinearConstraint):
        """``tau_min <= a u + b x + c <= tau_max`` with given per-gridpoint ``a, b, c`` (interpolation scheme)."""

        def __init__(self, a: np.ndarray, b: np.ndarray, c: np.ndarray, tau_min: np.ndarray, tau_max: np.ndarray,
                     gridpoints: np.ndarray) -> None:
            super().__init__()
            self.a, self.b, self.c = a, b, c
            self.dof = a.shape[1]
            self.tau_min, self.tau_max = tau_min, tau_max
            self.grid = gridpoints
            self.identical = True
            self.set_discretization_type(DiscretizationType.Interpolation)

        def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
            if gridpoints.shape != self.grid.shape or not np.array_equal(gridpoints, self.grid):
                raise ValueError("the torque constraint was built for other gridpoints")
            n = self.dof
            F = np.vstack([np.eye(n), -np.eye(n)])
            g = np.concatenate([self.tau_max, -self.tau_min])
            return canlinear_colloc_to_interpolate(self.a, self.b, self.c, F, g, None, None, gridpoints,
                                                   identical=True)

    return toppra, ToppraPath, TorqueConstraint


class TimeOptimalProfile:
    """The optimal ``sdot`` on a grid, with its playback ``evaluate(t) -> (x, xdot, xddot)``.

    ``ss`` (N+1) grid, ``sd`` (N+1) path velocities, ``u`` (N) the constant
    acceleration of each segment (from ``sd``: ``(sd_{i+1}^2 - sd_i^2) / (2 ds)``),
    ``t`` (N+1) the time at each gridpoint; ``duration = t[-1]``.
    """

    def __init__(self, ss: np.ndarray, sd: np.ndarray) -> None:
        self.ss = np.asarray(ss, dtype=float)
        self.sd = np.maximum(np.asarray(sd, dtype=float), 0.0)
        ds = np.diff(self.ss)
        self.u = (self.sd[1:] ** 2 - self.sd[:-1] ** 2) / (2.0 * ds)
        v = self.sd[1:] + self.sd[:-1]
        if np.any(v <= 0.0):
            raise ValueError("the profile stops inside the path (sdot = 0 at two neighbouring gridpoints)")
        self.t = np.concatenate([[0.0], np.cumsum(2.0 * ds / v)])
        self.duration = float(self.t[-1])
        self._t = self.t.tolist()
        self._s = self.ss.tolist()
        self._sd = self.sd.tolist()
        self._u = self.u.tolist()
        self.x_end = float(self.ss[-1])
        self.iterations = 0
        self.torque_excess = math.nan
        self.torque_excess_rel = math.nan

    def evaluate(self, t: float) -> tuple[float, float, float]:
        if t >= self.duration:
            return self.x_end, 0.0, 0.0
        if t <= 0.0:
            return self._s[0], self._sd[0], self._u[0]
        i = bisect.bisect_right(self._t, t) - 1
        tau = t - self._t[i]
        u = self._u[i]
        return self._s[i] + (self._sd[i] + 0.5 * u * tau) * tau, self._sd[i] + u * tau, u


def _torque_residual(prof: TimeOptimalProfile, dyn: PathDynamics, tau_min: np.ndarray,
                     tau_max: np.ndarray) -> tuple[float, float]:
    """Largest torque excess over (6), friction included, at both ends of every segment (absolute, relative)."""
    a, b, f, g = dyn.a, dyn.b, dyn.f, dyn.g
    sd, u = prof.sd, prof.u[:, None]
    x = (sd ** 2)[:, None]
    fr = f * sd[:, None]
    start = a[:-1] * u + b[:-1] * x[:-1] + fr[:-1] + g[:-1]
    end = a[1:] * u + b[1:] * x[1:] + fr[1:] + g[1:]
    over = np.maximum(np.maximum(start - tau_max, tau_min - start), np.maximum(end - tau_max, tau_min - end))
    scale = np.maximum(tau_max, -tau_min)
    return float(max(over.max(), 0.0)), float(max((over / scale).max(), 0.0))


def time_optimal_profile(path: GeometricPath, dynamics: InverseDynamics, limits: Limits, *, grid_points: int = 1001,
                         torque_margin: float = 0.0, tol: float = 1e-9, max_iterations: int = 50
                         ) -> TimeOptimalProfile:
    """TOPP-RA rest to rest along ``path`` under (6) and (7), viscous friction by fixed-point iteration."""
    if grid_points < 3:
        raise ValueError(f"grid_points must be at least 3, got {grid_points}")
    if not 0.0 <= torque_margin < 1.0:
        raise ValueError(f"torque_margin must be in [0, 1), got {torque_margin}")
    ss = np.linspace(path.x_start, path.x_end, int(grid_points))
    dyn = path_dynamics(dynamics, path, limits, ss)
    tau_min, tau_max = shrunk_torque_range(limits, torque_margin)
    toppra, ToppraPath, TorqueConstraint = _toppra()
    gpath = ToppraPath(path)
    velocity = toppra.constraint.JointVelocityConstraint(np.column_stack([limits.qdot_min, limits.qdot_max]))
    sd_prev = np.zeros(ss.size)
    sd = None
    iterations = 0
    for iterations in range(1, max_iterations + 1):
        c = dyn.g + dyn.f * sd_prev[:, None]
        torque = TorqueConstraint(dyn.a, dyn.b, c, tau_min, tau_max, ss)
        algo = toppra.algorithm.TOPPRA([velocity, torque], gpath, gridpoints=ss, solver_wrapper="seidel",
                                       parametrizer="ParametrizeConstAccel")
        result = algo.compute_parameterization(0.0, 0.0)
        sd = None if result is None or result[1] is None else np.asarray(result[1], dtype=float)
        if sd is None or not np.all(np.isfinite(sd)):
            raise RuntimeError(f"TOPP-RA found no parameterization of the path (iteration {iterations}): "
                               "the path is not feasible at rest under these limits")
        delta = float(np.max(np.abs(sd - sd_prev)))
        sd_prev = sd
        if not np.any(dyn.f) or delta <= tol * max(1.0, float(sd.max())):
            break
    prof = TimeOptimalProfile(ss, sd)
    prof.iterations = iterations
    prof.torque_excess, prof.torque_excess_rel = _torque_residual(prof, dyn, tau_min, tau_max)
    return prof


class PlayedBack:
    """A profile computed offline, played back: at sample k the profile's ``(x, xdot, xddot)`` at ``t``, with
    the KBE's bounds at that state (for the log; not used) and its computed-torque terms (the law (8)).
    A subclass sets ``profile`` (``evaluate(t) -> (x, xdot, xddot)``), ``timelaw`` and ``kbe``."""

    def reset(self) -> None:
        pass

    def sample(self, k: int, t: float, q: np.ndarray, qdot: np.ndarray) -> PathSample:
        x, xdot, xddot = self.profile.evaluate(t)
        bounds = self.kbe.evaluate(x, xdot, q, qdot)
        r, rdot, _ = self.timelaw.evaluate(t)
        return PathSample(x, xdot, xddot, r, rdot, bounds, bounds.u_max < bounds.u_min, self.kbe.terms())


@register("toppra", options=(
    TORQUE_MARGIN,
    Option("grid_points", int, 1001, "gridpoints of TOPP-RA's discretisation of the path", low=3),
))
class ToppraScaler(PlayedBack):
    """Playback of the time-optimal profile, computed once from the robot, path and limits.

    ``torque_margin`` (default 0) shrinks the torque range the optimization may
    use, as for ``atls``; ``grid_points`` (default 1001) is TOPP-RA's grid.
    """

    name = "toppra"

    def __init__(self, context: ScalerContext, options: dict[str, Any]) -> None:
        margin = options["torque_margin"]
        t0 = time.perf_counter()
        self.profile = time_optimal_profile(context.path, context.dynamics, context.limits,
                                            grid_points=options["grid_points"], torque_margin=margin)
        self.precompute_s = time.perf_counter() - t0
        self.timelaw = context.timelaw
        self.kbe = context.kbe(margin)

    def figures(self) -> dict[str, Any]:
        """The optimum's own figures, for ``atls compare``."""
        p = self.profile
        return {"toppra_duration_s": p.duration, "toppra_iterations": p.iterations,
                "toppra_torque_excess_rel": p.torque_excess_rel}


