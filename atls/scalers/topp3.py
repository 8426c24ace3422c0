"""The time-optimal third-order parameterization of the path (copp-py's TOPP3, PyPI ``copp-py``), played back.

Computed offline, once, in the constructor: the fastest rest-to-rest motion ``x(t)`` along ``Gamma``
under the joint-velocity bounds (7), the torque bounds (6) and, where the robot declares them, the
symmetric joint acceleration and jerk limits of its interface (``Limits.qddot_max``,
``Limits.qdddot_max``).  **It has no torque-rate constraint** (copp-py has none): where
``Limits.tau_rate_max`` is declared, this optimum does not respect it, and a comparison with the
third-order filter must say so.

The problem (Wang et al., Int. J. Mach. Tools Manuf. 215, 2026, as copp-py implements it) is posed on
a grid ``s_0 < ... < s_N`` in ``A = xdot^2`` and ``B = xddot`` at the nodes, with ``dA/ds = 2 B`` and
``B`` linear in ``s`` on each segment.  Along the path, with ``s = x``,

    qdot   = Gamma' xdot,
    qddot  = Gamma'' A + Gamma' B,
    qdddot = sqrt(A) (Gamma''' A + 3 Gamma'' B + Gamma' C),   C = dB/ds,
    tau    = (H Gamma'' + c(Gamma, Gamma')) A + H Gamma' B + F Gamma' sqrt(A) + g

(the ``a, b, f, g`` of :func:`atls.core.lookahead.path_dynamics`).  The jerk rows are not linear in
``A``: copp-py replaces ``1/sqrt(A)`` by its tangent at a reference profile (an inner, conservative
approximation at the nodes).  The reference is first the second-order optimum (copp-py's
``topp2_ra`` on the same rows), then the last solution, until the motion's time changes by less
than :data:`REL_TOL` (``Topp3Profile.iterations`` solves).  copp-py's torque rows are affine in
``(A, B)``, so the viscous friction ``F Gamma' sqrt(A)`` cannot be one of their terms (its
``add_torque_limits`` with our ``tau`` as callback would fold it into the ``A`` term, exact only at
``xdot = 1``); it enters the rows' constant part at the reference profile's speed, re-evaluated at
every iteration, so at the fixed point it is the friction of the final profile.

``Gamma'''``: the path kind's own (``evaluate3``) where it provides it; else the central difference
of ``Gamma''`` over ``1e-5`` of the path's range (``O(h^2)``).

Solver: copp-py's TOPP3-LP (Clarabel's interior point on the LP whose objective is copp-py's linear
approximation of the time).  Its SOCP variant (the exact time objective) reaches the same time
within 2e-6 on ``panda_spline``'s path and costs 30-50 % more a solve, so LP is used.

Playback, exact from the profile's representation: on a moving segment ``sddot = B_i + k (s - s_i)``,
``k = (B_{i+1} - B_i) / (s_{i+1} - s_i)``, a linear ODE in time whose solution is closed-form
(:func:`segment_motion`), from the node times copp-py integrates (``s_to_t_topp3``); on copp-py's
stationary boundary intervals the jerk is constant, ``s - s_0 = c t^3``; after the end, ``x = x_end``
at rest.  The sample also carries the KBE's bounds at the played state (for the log: the bounds are
not used) and its computed-torque terms, which the controller reuses.

The constraints hold at the nodes only; between them they may be crossed.  :func:`crossings`
evaluates the played-back joint velocity, acceleration, jerk and torque (friction included) at the
control samples ``t = kT`` and records the largest ratio to each limit (``velocity_ratio``,
``acceleration_ratio``, ``jerk_ratio``, ``torque_ratio``: 1 is at the limit, NaN where the limit is
not declared), on the profile and on the scaler; ``precompute_s`` is the wall-clock time of the
offline computation.  On ``panda_spline``'s path with Franka's limits the acceleration crosses its limit
by 20 % on the first and last moving segment: next to copp-py's stationary interval ``B`` falls within
one segment from that interval's end value to what the bound allows, and ``A``, quadratic in ``s``,
bulges above its chord between two nodes that meet the bound (a finer grid scales the picture, it does
not remove it); elsewhere every ratio is within 0.1 %.
"""

from __future__ import annotations

import bisect
import importlib.util
import math
import time
from typing import Any

import numpy as np

from atls.core.bounds import shrunk_torque_range
from atls.core.dynamics import Dynamics, Limits
from atls.core.lookahead import PathDynamics, path_dynamics
from atls.core.paths import GeometricPath, derivatives_of
from atls.scalers import TORQUE_MARGIN, Option, ScalerContext, register
from atls.scalers.toppra import PlayedBack

__all__ = ["Topp3Scaler", "Topp3Profile", "Topp3Error", "topp3_profile", "segment_motion", "crossings",
           "path_derivatives", "DEFAULT_GRID_POINTS", "REL_TOL"]

if importlib.util.find_spec("copp_py") is None:  # reported by the registry as unavailable, as an import would be
    raise ModuleNotFoundError("No module named 'copp_py'", name="copp_py")

import copp_py as copp  # noqa: E402  (after the check above, which names the missing package)

DEFAULT_GRID_POINTS = 601
"""Grid points of the default discretisation: on ``panda_spline``'s path with Franka's limits the time
changes by 0.34 % from 601 to 1201 points (by 0.49 % from 501 to 1001)."""

REL_TOL = 1e-3
"""The re-linearisation stops when the time changes by less than this fraction."""

MAX_ITERATIONS = 20
"""Re-linearisations at most (then the last profile is kept, with ``converged`` false)."""

_FD_STEP = 1e-5
"""Step of the central difference for ``Gamma'''``, as a fraction of the path's range."""

_SERIES_Z = 1e-3
"""Below this ``|k tau^2|`` the closed form's functions are summed as series (no cancellation)."""


class Topp3Error(RuntimeError):
    """copp-py could not compute the third-order optimum (infeasible start, a solver status); the
    message names the scaler, the step and copp-py's account."""


def path_derivatives(path: GeometricPath, ss: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``[Gamma, Gamma', Gamma'']`` (shape ``(N, 3, n)``) and ``Gamma'''`` (``(N, n)``) at the points ``ss``
    of ``path``: its own ``evaluate3`` where the kind provides it (:func:`atls.core.paths.derivatives_of`),
    else the central difference of ``Gamma''`` over ``1e-5`` of the path's range."""
    n = path.n
    g = np.zeros((len(ss), 3, n))
    g3 = np.zeros((len(ss), n))
    if derivatives_of(path) >= 3 and callable(getattr(path, "evaluate3", None)):
        four = np.zeros((4, n))
        for i, s in enumerate(ss):
            path.evaluate3(float(s), four)  # type: ignore[attr-defined]
            g[i] = four[:3]
            g3[i] = four[3]
        return g, g3
    h = _FD_STEP * (path.x_end - path.x_start)
    plus = np.zeros((3, n))
    minus = np.zeros((3, n))
    for i, s in enumerate(ss):
        s = float(s)
        path.evaluate(s, g[i])
        path.evaluate(s + h, plus)
        path.evaluate(s - h, minus)
        g3[i] = (plus[2] - minus[2]) / (2.0 * h)
    return g, g3


def _series_c_s(z: float) -> tuple[float, float]:
    """``C(z) = (cosh sqrt(z) - 1) / z`` and ``S(z) = sinh sqrt(z) / sqrt(z)`` (their analytic
    continuations for ``z < 0``: ``(1 - cos sqrt(-z)) / -z``, ``sin sqrt(-z) / sqrt(-z)``)."""
    if abs(z) < _SERIES_Z:
        return 0.5 + z / 24.0 + z * z / 720.0, 1.0 + z / 6.0 + z * z / 120.0
    if z > 0.0:
        w = math.sqrt(z)
        return (math.cosh(w) - 1.0) / z, math.sinh(w) / w
    w = math.sqrt(-z)
    return (1.0 - math.cos(w)) / -z, math.sin(w) / w


def segment_motion(v0: float, b0: float, k: float, tau: float) -> tuple[float, float, float, float]:
    """The motion on one segment ``tau`` [s] after its start node: ``(sigma, sdot, sddot, sdddot)``.

    ``sigma = s - s_i`` solves ``sigma'' = b0 + k sigma``, ``sigma(0) = 0``, ``sigma'(0) = v0``
    (copp-py's segment: ``B`` linear in ``s`` with slope ``k`` [1/s^2], ``B = b0`` [path units/s^2]
    at the node, speed ``v0`` [path units/s] there):

        sigma  = v0 tau S(z) + b0 tau^2 C(z),   z = k tau^2,
        sdot   = v0 (1 + z C(z)) + b0 tau S(z),
        sddot  = b0 + k sigma,   sdddot = k sdot,

    with ``C``, ``S`` the even functions ``(cosh sqrt(z) - 1) / z``, ``sinh sqrt(z) / sqrt(z)``."""
    z = k * tau * tau
    c, s = _series_c_s(z)
    sigma = v0 * tau * s + b0 * tau * tau * c
    sdot = v0 * (1.0 + z * c) + b0 * tau * s
    return sigma, sdot, b0 + k * sigma, k * sdot


class Topp3Profile:
    """copp-py's node profile ``A = xdot^2``, ``B = xddot`` on ``ss``, with its playback.

    ``num_stationary = (n0, n1)``: the first ``n0`` and last ``n1`` intervals are copp-py's
    stationary boundary intervals (constant jerk from and to rest).  ``t`` (N+1) are the node times
    (copp-py's ``s_to_t_topp3``), ``duration = t[-1]``.  ``evaluate(t) -> (x, xdot, xddot)`` and
    ``evaluate3(t) -> (x, xdot, xddot, xdddot)``; after the end, ``x = x_end`` at rest.
    """

    def __init__(self, ss: np.ndarray, a: np.ndarray, b: np.ndarray, num_stationary: tuple[int, int]) -> None:
        self.ss = np.asarray(ss, dtype=float)
        self.a = np.maximum(np.asarray(a, dtype=float), 0.0)
        self.b = np.asarray(b, dtype=float)
        self.num_stationary = (int(num_stationary[0]), int(num_stationary[1]))
        total, t = copp.interpolation.s_to_t_topp3(self.ss, copp.Profile3rd(self.a, self.b, self.num_stationary))
        if not math.isfinite(total) or len(t) != len(self.ss) or np.any(np.diff(t) <= 0.0):
            raise Topp3Error("topp3: the profile stops inside the path (its time is not finite)")
        self.t = np.asarray(t, dtype=float)
        self.duration = float(total)
        self.x_start, self.x_end = float(self.ss[0]), float(self.ss[-1])
        n0, n1 = self.num_stationary
        last = len(self.ss) - 1
        # constant jerk on the stationary intervals: s - s_0 = c0 t^3 and s - s_N = c1 (t - t_N)^3,
        # c from the node where the stationary block meets the moving part
        self._c0 = self._cubic(self.a[n0], self.ss[n0] - self.ss[0]) if n0 else 0.0
        self._c1 = self._cubic(self.a[last - n1], self.ss[-1] - self.ss[last - n1]) if n1 else 0.0
        self._t_moving = (float(self.t[n0]), float(self.t[last - n1]))
        self._tl = self.t.tolist()
        self._sl = self.ss.tolist()
        self._v = np.sqrt(self.a).tolist()
        self._bl = self.b.tolist()
        self._k = (np.diff(self.b) / np.diff(self.ss)).tolist()
        self._last_moving = last - n1 - 1
        self._first_moving = n0
        self.iterations = 0
        self.durations: list[float] = []
        self.converged = False
        self.precompute_s = math.nan
        self.velocity_ratio = math.nan
        self.acceleration_ratio = math.nan
        self.jerk_ratio = math.nan
        self.torque_ratio = math.nan

    @staticmethod
    def _cubic(a_node: float, ds: float) -> float:
        """``c`` of ``s = c t^3`` that reaches ``A = a_node`` after ``ds``: ``A^(3/2) / (27 ds^2)``."""
        return a_node ** 1.5 / (27.0 * ds * ds)

    def evaluate3(self, t: float) -> tuple[float, float, float, float]:
        """``(x, xdot, xddot, xdddot)`` of the played-back profile at ``t`` [s]."""
        if t >= self.duration:
            return self.x_end, 0.0, 0.0, 0.0
        if t <= 0.0:
            t = 0.0
        t_first, t_last = self._t_moving
        if t < t_first:
            c = self._c0
            return self.x_start + c * t ** 3, 3.0 * c * t * t, 6.0 * c * t, 6.0 * c
        if t > t_last:
            c, d = self._c1, t - self.duration
            return self.x_end + c * d ** 3, 3.0 * c * d * d, 6.0 * c * d, 6.0 * c
        i = bisect.bisect_right(self._tl, t) - 1
        i = min(max(i, self._first_moving), self._last_moving)
        sigma, sdot, sddot, sdddot = segment_motion(self._v[i], self._bl[i], self._k[i], t - self._tl[i])
        return self._sl[i] + sigma, sdot, sddot, sdddot

    def evaluate(self, t: float) -> tuple[float, float, float]:
        """``(x, xdot, xddot)`` of the played-back profile at ``t`` [s]."""
        x, xdot, xddot, _ = self.evaluate3(t)
        return x, xdot, xddot


def _rows(ss: np.ndarray, g: np.ndarray, g3: np.ndarray, dyn: PathDynamics, limits: Limits, tau_min: np.ndarray,
          tau_max: np.ndarray, speed: np.ndarray) -> "copp.Robot":
    """copp-py's constraint buffer on ``ss``: (7), the declared acceleration and jerk limits, and (6) as
    raw rows ``(H Gamma'' + c) A + H Gamma' B <= tau_max - g - F Gamma' speed`` (and the lower ones),
    the friction at the given node ``speed``."""
    m, n = len(ss), g.shape[2]
    robot = copp.Robot(n, capacity=m)
    robot.append_s(ss)
    robot.set_q(g[:, 0], g[:, 1], g[:, 2], 0, dddq=g3)
    robot.add_velocity_limits(limits.qdot_max, limits.qdot_min, start_idx_s=0)
    if limits.qddot_max is not None:
        robot.add_acceleration_limits(limits.qddot_max, -limits.qddot_max, start_idx_s=0)
    if limits.qdddot_max is not None:
        robot.add_jerk_limits(limits.qdddot_max, -limits.qdddot_max, start_idx_s=0)
    rest = dyn.g + dyn.f * speed[:, None]
    rows = robot.constraints
    rows.add_constraint_2nd(dyn.b, dyn.a, np.broadcast_to(tau_max, (m, n)) - rest, 0)
    rows.add_constraint_2nd(dyn.b, dyn.a, np.broadcast_to(tau_min, (m, n)) - rest, 0, is_negative=True)
    return robot


def _solve(robot: "copp.Robot", reference: np.ndarray, iteration: int) -> "copp.Profile3rd":
    """One TOPP3-LP solve linearised about ``reference``; a :class:`Topp3Error` with the solver status."""
    try:
        problem = copp.solver.topp3_lp.Problem(robot.constraints, reference, idx_s_start=0, a_boundary=(0.0, 0.0),
                                               b_boundary=(0.0, 0.0), num_stationary_max=1)
        result = copp.solver.topp3_lp.solve_expert(problem)
    except copp.CoppError as exc:
        raise Topp3Error(f"topp3: copp-py's TOPP3-LP failed at iteration {iteration}: {exc}") from None
    if result.profile is None:
        status = str(result.solver_status).rsplit(".", 1)[-1]
        why = ("the path is not feasible at rest under these limits" if "PRIMAL_INFEASIBLE" in status
               else "Clarabel did not converge; another grid_points may")
        raise Topp3Error(f"topp3: copp-py's TOPP3-LP ended with status {status} at iteration {iteration}, "
                         f"no accepted profile: {why}")
    return result.profile


def _second_order(robot: "copp.Robot", m: int) -> np.ndarray:
    """copp-py's TOPP2-RA optimum ``A`` on the same rows (the jerk rows left out): the first reference."""
    try:
        return copp.solver.topp2_ra.solve(copp.solver.topp2_ra.Problem(robot.constraints, (0, m - 1), (0.0, 0.0)))
    except copp.CoppError as exc:
        raise Topp3Error("topp3: copp-py's TOPP2-RA (the first linearisation reference) found no profile: the path "
                         f"is not feasible at rest under these limits ({exc})") from None


def _ratio(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """The largest ``v / hi`` (where ``v > 0``) or ``v / lo`` (where ``v < 0``) over all rows and joints."""
    return float(np.max(np.maximum(v / hi, v / lo), initial=0.0))


def crossings(profile: Topp3Profile, path: GeometricPath, dynamics: Dynamics, limits: Limits, tau_min: np.ndarray,
              tau_max: np.ndarray, T: float) -> dict[str, float]:
    """The largest ratio of the played-back joint velocity, acceleration, jerk and torque to their limits
    at the samples ``t = kT`` [s] up to the end of ``profile`` (the limits crossed between grid points).

    ``qdot = Gamma' xdot``, ``qddot = Gamma'' xdot^2 + Gamma' xddot``, ``qdddot = Gamma''' xdot^3 +
    3 Gamma'' xdot xddot + Gamma' xdddot``, ``tau = dynamics.tau(Gamma, qdot, qddot)`` (friction
    included), against ``limits.qdot_min/qdot_max``, ``qddot_max``, ``qdddot_max`` (NaN where not
    declared) and ``[tau_min, tau_max]`` [N m] (the range the optimum was computed under).  Returns
    ``{"velocity": .., "acceleration": .., "jerk": .., "torque": ..}``; 1 is at a limit."""
    times = np.arange(0.0, profile.duration + T, T)
    motion = np.array([profile.evaluate3(float(t)) for t in times])
    g, g3 = path_derivatives(path, motion[:, 0])
    x1, x2, x3 = motion[:, 1:2], motion[:, 2:3], motion[:, 3:4]
    qd = g[:, 1] * x1
    qdd = g[:, 2] * x1 ** 2 + g[:, 1] * x2
    qddd = g3 * x1 ** 3 + 3.0 * g[:, 2] * x1 * x2 + g[:, 1] * x3
    tau = np.array([dynamics.tau(g[i, 0], qd[i], qdd[i]) for i in range(len(times))])
    out = {"velocity": _ratio(qd, limits.qdot_min, limits.qdot_max), "torque": _ratio(tau, tau_min, tau_max),
           "acceleration": math.nan, "jerk": math.nan}
    if limits.qddot_max is not None:
        out["acceleration"] = float(np.max(np.abs(qdd) / limits.qddot_max))
    if limits.qdddot_max is not None:
        out["jerk"] = float(np.max(np.abs(qddd) / limits.qdddot_max))
    return out


def topp3_profile(path: GeometricPath, dynamics: Dynamics, limits: Limits, *, grid_points: int = DEFAULT_GRID_POINTS,
                  torque_margin: float = 0.0, T: float = 1e-3, rel_tol: float = REL_TOL,
                  max_iterations: int = MAX_ITERATIONS) -> Topp3Profile:
    """copp-py's TOPP3 rest to rest along ``path`` under (6), (7) and the declared acceleration and jerk
    limits of ``limits``, re-linearised until the time changes by less than ``rel_tol``.

    Args:
        path: the geometric path; dynamics: its inverse dynamics (5) (friction included);
        limits: the robot's limits; grid_points: copp-py's grid (at least 4);
        torque_margin: the fraction of the torque range kept back (:data:`atls.scalers.TORQUE_MARGIN`);
        T: the sample time [s] at which :func:`crossings` checks the played-back motion;
        rel_tol, max_iterations: the re-linearisation's stop.

    Returns the :class:`Topp3Profile` with ``iterations``, ``durations`` (one a solve), ``converged``
    and the crossing ratios set; raises :class:`Topp3Error` where copp-py fails."""
    if grid_points < 4:
        raise ValueError(f"grid_points must be at least 4, got {grid_points}")
    tau_min, tau_max = shrunk_torque_range(limits, torque_margin)
    ss = np.linspace(path.x_start, path.x_end, int(grid_points))
    g, g3 = path_derivatives(path, ss)
    dyn = path_dynamics(dynamics, path, limits, ss)
    friction = bool(np.any(dyn.f))
    robot = _rows(ss, g, g3, dyn, limits, tau_min, tau_max, np.zeros(ss.size))
    reference = _second_order(robot, ss.size)
    if friction:  # the TOPP2 reference was solved without friction: rows with its speed
        robot = _rows(ss, g, g3, dyn, limits, tau_min, tau_max, np.sqrt(np.maximum(reference, 0.0)))
    durations: list[float] = []
    solution = None
    converged = False
    for iteration in range(1, max_iterations + 1):
        solution = _solve(robot, reference, iteration)
        durations.append(Topp3Profile(ss, solution.a, solution.b, solution.num_stationary).duration)
        if len(durations) > 1 and abs(durations[-1] - durations[-2]) < rel_tol * durations[-1]:
            converged = True
            break
        reference = np.maximum(solution.a, 0.0)
        if friction:
            robot = _rows(ss, g, g3, dyn, limits, tau_min, tau_max, np.sqrt(reference))
    prof = Topp3Profile(ss, solution.a, solution.b, solution.num_stationary)
    prof.iterations = len(durations)
    prof.durations = durations
    prof.converged = converged
    ratios = crossings(prof, path, dynamics, limits, tau_min, tau_max, T)
    prof.velocity_ratio, prof.acceleration_ratio = ratios["velocity"], ratios["acceleration"]
    prof.jerk_ratio, prof.torque_ratio = ratios["jerk"], ratios["torque"]
    return prof


@register("topp3", options=(
    TORQUE_MARGIN,
    Option("grid_points", int, DEFAULT_GRID_POINTS, "gridpoints of copp-py's TOPP3 discretisation of the path",
           low=4),
))
class Topp3Scaler(PlayedBack):
    """Playback of copp-py's third-order optimum, computed once from the robot, path and limits.

    ``torque_margin`` (default 0) shrinks the torque range the optimization may use, as for ``atls``;
    ``grid_points`` (default :data:`DEFAULT_GRID_POINTS`) is copp-py's grid.  No torque-rate
    constraint (see the module text).
    """

    name = "topp3"

    def __init__(self, context: ScalerContext, options: dict[str, Any]) -> None:
        margin = options["torque_margin"]
        t0 = time.perf_counter()
        self.profile = topp3_profile(context.path, context.dynamics, context.limits,
                                     grid_points=options["grid_points"], torque_margin=margin, T=context.T)
        self.precompute_s = time.perf_counter() - t0
        p = self.profile
        p.precompute_s = self.precompute_s
        self.iterations = p.iterations
        self.velocity_ratio, self.acceleration_ratio = p.velocity_ratio, p.acceleration_ratio
        self.jerk_ratio, self.torque_ratio = p.jerk_ratio, p.torque_ratio
        self.timelaw = context.timelaw
        self.kbe = context.kbe(margin)

    def figures(self) -> dict[str, Any]:
        """The optimum's own figures, for ``atls compare``."""
        p = self.profile
        return {"topp3_duration_s": p.duration, "topp3_iterations": p.iterations,
                "topp3_velocity_ratio": p.velocity_ratio, "topp3_acceleration_ratio": p.acceleration_ratio,
                "topp3_jerk_ratio": p.jerk_ratio, "topp3_torque_ratio": p.torque_ratio}

