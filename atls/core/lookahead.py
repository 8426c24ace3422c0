"""The path's controllable velocity: the look-ahead that the paper only hints at.

Sec. III of the paper ends by remarking that where the velocity bound shrinks
along the path faster than the torques can slow the path down, the filter needs
"an appropriate reduction of xdot_max".  This module computes that reduction
once, before a run: for each x, the largest path velocity from which the path
can still be followed to its end (at rest) without leaving the velocity bound
(15) and with accelerations that the torque bounds (6) allow.

The math
--------
Along the path ``q = Gamma(x)``, ``qdot = Gamma' xdot``,
``qddot = Gamma'' xdot^2 + Gamma' xddot``, and the nominal dynamics (5),
without the feedback terms of (8), are affine in ``xddot``::

    tau(x, xdot, xddot) = a(x) xddot + b(x) xdot^2 + f(x) xdot + g(x)
    a = H(Gamma) Gamma'                    (the b1 of eq. 10)
    b = H(Gamma) Gamma'' + c(Gamma, Gamma')  (c is quadratic in the velocity)
    f = F Gamma'                           (viscous friction)
    g = g(Gamma)                           (gravity)

They are read off the inverse dynamics at three points:
``g = tau(Gamma, 0, 0)``, ``tau(Gamma, +-Gamma', Gamma'') = b +- f + g``.
The torque range is shrunk about its centre by the ``margin`` (a fraction of
the range kept for the feedback terms and noise), as the KBE's
``torque_margin`` shrinks it: ``[tau_lo, tau_hi]``.  Per joint with
``a_j != 0`` the bounds ``tau_lo_j <= tau_j <= tau_hi_j`` give
``psi_j(v) <= xddot <= phi_j(v)``, each a quadratic in ``v = xdot``::

    psi_j(v) = alpha_j v^2 + beta_j v + (tau_psi_j - g_j) / a_j
    phi_j(v) = alpha_j v^2 + beta_j v + (tau_phi_j - g_j) / a_j
    alpha_j = -b_j / a_j,  beta_j = -f_j / a_j,
    (tau_psi, tau_phi) = (tau_lo, tau_hi) if a_j > 0 else (tau_hi, tau_lo);

a joint with ``a_j = 0`` bounds ``v`` alone: ``tau_lo_j <= b_j v^2 + f_j v + g_j <= tau_hi_j``.
The acceleration range at ``(x, v)`` is ``[U^-, U^+] = [max_j psi_j, min_j phi_j]``;
it is empty (``U^+ < U^-``) above the torque-limited maximum velocity.

The backward pass (TOPP-RA's controllable sets, Pham & Pham, IEEE T-RO 2018)
-----------------------------------------------------------------------------
On the uniform grid ``x_i = x_start + i Delta``, ``i = 0..N``, the path
acceleration is constant on each segment and the constraints are taken at the
segment's start (TOPP-RA's collocation), so that
``v_{i+1}^2 = v_i^2 + 2 Delta u_i``.  The controllable set ``K_i`` is the set of
``v_i`` in ``[0, xdot^+(x_i)]`` for which some ``u_i`` in ``[U^-(x_i, v_i),
U^+(x_i, v_i)]`` puts ``v_{i+1}`` in ``K_{i+1} = [lo_{i+1}, hi_{i+1}]``;
``K_N`` is the torque-feasible part of ``[0, min(v_end, xdot^+(x_end))]``
(``v_end = 0``: at rest at the end; ``v_end = inf``: the end left free).
Such a ``u_i`` exists iff every lower bound on ``u_i`` is below every upper bound::

    lower: psi_j(v),  (lo_{i+1}^2 - v^2) / (2 Delta)
    upper: phi_k(v),  (hi_{i+1}^2 - v^2) / (2 Delta)

and every pair (lower - upper <= 0) is a quadratic inequality in ``v`` (as are
the ``a_j = 0`` conditions; ``psi_j <= phi_j`` always holds).  ``K_i`` is
therefore a union of intervals whose ends are roots of these quadratics:
``lo_i`` and ``hi_i`` come from the roots (every inequality evaluated at the
roots and between them), exact to rounding, with no search over velocities.
Where the acceleration range is empty (above the torque-limited maximum
velocity) the pair ``psi_j - phi_k`` is violated, so such states are never in
``K_i``.  ``v_c(x_i) = hi_i`` is the controllable velocity: from
``(x_i, hi_i)`` some feasible ``u_i`` reaches ``x_{i+1}`` at a velocity in
``K_{i+1}``, and no larger velocity at ``x_i`` has one.  (Each ``K_i`` found
here is one interval on the experiments' paths: ``components`` reports it.)
Where every ``Gamma'_j = 0`` (a clamped spline's ends) ``xdot^+`` is infinite
and the torques alone bound ``v``; the search for roots there stops at ten
times the largest finite ``xdot^+`` of the path.

Between grid points ``v_c^2`` is linear in x (the constant-``u`` motion of the
segment); past ``x_end`` it is ``v_c(x_end)``, before ``x_start`` ``v_c(x_start)``.
The discretisation error is first order in ``Delta`` (constraints frozen at
each segment's start); tests/test_lookahead.py measures it by refining the
grid, and the look-ahead's ``margin`` is far larger than the torque it costs.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from atls.core.bounds import shrunk_torque_range, velocity_bound
from atls.core.dynamics import Dynamics, Limits
from atls.core.paths import GeometricPath

__all__ = [
    "PathDynamics",
    "ControllableVelocity",
    "path_dynamics",
    "shrunk_torque_range",
    "acceleration_range",
    "controllable_velocity",
    "DEFAULT_GRID",
    "DEFAULT_MARGIN",
]

DEFAULT_GRID = 2000
"""Segments of the uniform grid in x (tests/test_lookahead.py bounds its error)."""

DEFAULT_MARGIN = 0.1
"""Fraction of each joint's torque range left out of the look-ahead, for the
feedback terms and noise (the ``atls_lookahead`` scaler's ``lookahead_margin``)."""

_TOL = 1e-12
"""Relative tolerance of an inequality evaluated at one of its own roots."""

_A_ZERO = 1e-12
"""``a_j`` counts as 0 below this fraction of the path's largest ``|a|`` (``Gamma'_j = 0``)."""


@dataclass(frozen=True)
class PathDynamics:
    """The dynamics along the path on a grid: ``tau = a xddot + b xdot^2 + f xdot + g``
    (each ``(N + 1, n)``), the KBE velocity bound ``cap = xdot^+(x)`` of eq. (15), and
    ``nz``, where ``a_j != 0`` (the joints whose torque the path acceleration moves)."""

    x: np.ndarray
    a: np.ndarray
    b: np.ndarray
    f: np.ndarray
    g: np.ndarray
    cap: np.ndarray
    nz: np.ndarray

    def torque(self, i: int, v: float, u: float) -> np.ndarray:
        """The nominal joint torques at grid point ``i``, path velocity ``v``, acceleration ``u``."""
        return self.a[i] * u + self.b[i] * (v * v) + self.f[i] * v + self.g[i]


def path_dynamics(dynamics: Dynamics, path: GeometricPath, limits: Limits, x: np.ndarray) -> PathDynamics:
    """``a, b, f, g`` and ``xdot^+`` at the points ``x`` [path units] of ``path``, from the inverse
    ``dynamics`` and the velocity bounds of ``limits`` (see the module text)."""
    n = path.n
    m = len(x)
    gam = np.zeros((3, n))
    zero = np.zeros(n)
    path.evaluate(float(x[0]), gam)
    rows = len(dynamics.inertia_times(gam[0], gam[1]))  # n, or more: a model with rows of its own appended
    out = {k: np.zeros((m, rows)) for k in ("a", "b", "f", "g")}
    cap = np.zeros(m)
    qmin, qmax = limits.qdot_min.tolist(), limits.qdot_max.tolist()
    for i, xi in enumerate(x):
        path.evaluate(float(xi), gam)
        q, g1, g2 = gam[0], gam[1], gam[2]
        g0 = dynamics.tau(q, zero, zero)
        plus = dynamics.tau(q, g1, g2)
        minus = dynamics.tau(q, -g1, g2)
        out["a"][i] = dynamics.inertia_times(q, g1)
        out["b"][i] = 0.5 * (plus + minus) - g0
        out["f"][i] = 0.5 * (plus - minus)
        out["g"][i] = g0
        cap[i] = velocity_bound(g1.tolist(), qmin, qmax)
    a = out["a"]
    nz = np.abs(a) > _A_ZERO * max(float(np.abs(a).max(initial=0.0)), 1e-300)
    return PathDynamics(np.asarray(x, dtype=float), a, out["b"], out["f"], out["g"], cap, nz)


def acceleration_range(
    pd: PathDynamics, i: int, v: float, tau_lo: np.ndarray, tau_hi: np.ndarray
) -> tuple[float, float]:
    """``(U^-, U^+)`` [path units/s^2] of the nominal dynamics ``pd`` at grid point ``i`` and velocity
    ``v`` [path units/s], for the torque bounds ``tau_lo`` and ``tau_hi`` [N m] (``U^+ < U^-`` when
    empty; ``(inf, -inf)`` when a joint with ``a_j = 0`` is out of range)."""
    a = pd.a[i]
    rest = pd.b[i] * (v * v) + pd.f[i] * v + pd.g[i]
    u_lo, u_hi = -math.inf, math.inf
    for aj, nzj, rj, lo, hi in zip(a.tolist(), pd.nz[i].tolist(), rest.tolist(), tau_lo.tolist(),
                                   tau_hi.tolist()):
        if not nzj:
            if not lo <= rj <= hi:
                return math.inf, -math.inf
            continue
        p, q = (lo - rj) / aj, (hi - rj) / aj
        if aj < 0.0:
            p, q = q, p
        u_lo, u_hi = max(u_lo, p), min(u_hi, q)
    return u_lo, u_hi


@dataclass(frozen=True)
class ControllableVelocity:
    """The controllable velocity ``v_c(x)`` on a uniform grid, callable at any x.

    ``hi`` and ``lo`` are the ends of the controllable sets ``K_i`` (``hi`` is
    ``v_c``); ``u[i]`` is the path acceleration of segment i along ``hi``;
    ``components`` is the largest number of disjoint intervals found in one
    ``K_i`` (1: every set is an interval, as the backward pass assumes of
    ``K_{i+1}``); ``seconds`` is the time the computation took.
    """

    x0: float
    x1: float
    dx: float
    hi: np.ndarray
    lo: np.ndarray
    u: np.ndarray
    cap: np.ndarray
    margin: float
    tau_lo: np.ndarray
    tau_hi: np.ndarray
    v_end: float
    components: int
    seconds: float
    dynamics: PathDynamics = field(repr=False)
    _w: list = field(repr=False, default_factory=list)

    @property
    def x(self) -> np.ndarray:
        """The grid's path coordinates [path units]."""
        return self.dynamics.x

    @property
    def n_segments(self) -> int:
        """The number of grid segments (grid points less one)."""
        return len(self.hi) - 1

    def __call__(self, x: float) -> float:
        """``v_c(x)``: ``v_c^2`` linear in x between grid points."""
        w = self._w
        if x >= self.x1:
            return self.v_end
        s = (x - self.x0) / self.dx
        if s <= 0.0:
            return math.sqrt(w[0])
        i = int(s)
        n = len(w) - 1
        if i >= n:  # rounding just below x1
            i = n - 1
        wi = w[i]
        val = wi + (s - i) * (w[i + 1] - wi)
        return math.sqrt(val) if val > 0.0 else 0.0


_INACTIVE = np.array([0.0, 0.0, -1.0])
"""A quadratic row that always holds (``-1 <= 0``): the place of a constraint that does not apply."""


def _roots(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Real roots of ``p v^2 + q v + r`` elementwise (linear where ``p = 0``), NaN where none:
    an array of shape ``p.shape + (2,)``."""
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        disc = q * q - 4.0 * p * r
        sq = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
        t = -0.5 * (q + np.copysign(sq, q))
        quad = p != 0.0
        r1 = np.where(quad, t / p, np.where(q != 0.0, -r / q, np.nan))
        r2 = np.where(quad & (t != 0.0), r / t, np.nan)
    return np.stack([r1, r2], axis=-1)


def _scalar_roots(rows: list[list[float]]) -> list[float]:
    """Real roots of a few quadratics ``(p, q, r)``: :func:`_roots` without numpy's per-call cost."""
    out = []
    for p, q, r in rows:
        if p == 0.0:
            if q != 0.0:
                out.append(-r / q)
            continue
        disc = q * q - 4.0 * p * r
        if disc < 0.0:
            continue
        t = -0.5 * (q + math.copysign(math.sqrt(disc), q))
        out.append(t / p)
        if t != 0.0:
            out.append(r / t)
    return out


def _feasible_set(quads: np.ndarray, roots: np.ndarray, top: float) -> tuple[float, float, int]:
    """``(lowest, highest, components)`` of ``{v in [0, top] : every quads[k](v) <= 0}``
    (``quads`` is ``(K, 3)``, rows ``(p, q, r)``; ``roots`` holds their real roots, NaN
    allowed); ``(nan, nan, 0)`` when empty.  Every inequality is evaluated at ``0``,
    ``top``, the roots between them and the midpoints between those, which decides the
    set exactly (no inequality changes sign between two consecutive points)."""
    roots = roots[(roots > 0.0) & (roots < top)]
    pts = np.sort(np.concatenate([[0.0, top], roots]))
    seq = np.empty(2 * len(pts) - 1)
    seq[0::2] = pts
    seq[1::2] = 0.5 * (pts[:-1] + pts[1:])
    p, q, r = quads[:, 0:1], quads[:, 1:2], quads[:, 2:3]
    val = (p * seq + q) * seq + r
    scale = (np.abs(p) * seq + np.abs(q)) * seq + np.abs(r)
    ok = np.all(val <= _TOL * scale, axis=0)
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return math.nan, math.nan, 0
    components = 1 + int(np.count_nonzero(np.diff(idx) > 1))
    return float(seq[idx[0]]), float(seq[idx[-1]]), components


def _masked(rows: np.ndarray, active: np.ndarray) -> np.ndarray:
    """``rows[..., 3]`` where ``active``, else the always-true row."""
    return np.where(active[..., None], rows, _INACTIVE)


def controllable_velocity(
    dynamics: Dynamics,
    path: GeometricPath,
    limits: Limits,
    margin: float = DEFAULT_MARGIN,
    n_grid: int = DEFAULT_GRID,
    v_end: float = 0.0,
) -> ControllableVelocity:
    """The backward pass of the module text on ``n_grid`` uniform segments of the path.

    ``dynamics`` is the inverse dynamics (the KBE's model), ``path`` the path, ``limits`` the torque
    and velocity bounds; ``margin`` shrinks the torque bounds by that fraction (0.05: 5 %).

    ``v_end`` is the path velocity allowed at ``x_end``: 0 (the default) ends at
    rest; ``math.inf`` leaves the end free (only the bounds at ``x_end`` apply,
    the motion may go on past it).  Raises ``ValueError`` when some controllable
    set is empty (no motion under these limits follows the path to its end).
    """
    if isinstance(n_grid, bool) or not isinstance(n_grid, int) or n_grid < 1:
        raise ValueError(f"n_grid must be an integer >= 1, got {n_grid!r}")
    if not v_end >= 0.0:  # also rejects NaN
        raise ValueError(f"v_end must be >= 0, got {v_end}")
    t0 = time.perf_counter()
    tau_lo, tau_hi = shrunk_torque_range(limits, margin)
    x = np.linspace(path.x_start, path.x_end, n_grid + 1)
    dx = float(x[1] - x[0])
    pd = path_dynamics(dynamics, path, limits, x)
    a, b, f, g = pd.a, pd.b, pd.f, pd.g
    n = a.shape[1]
    finite_caps = pd.cap[np.isfinite(pd.cap)]
    v_top = 10.0 * float(finite_caps.max()) if finite_caps.size else 1e3
    top = np.where(np.isfinite(pd.cap), pd.cap, v_top)  # the search ceiling where Gamma' = 0
    top[-1] = min(top[-1], v_end)

    # per joint, where a_j != 0: psi_j <= u <= phi_j, rows (alpha, beta, gamma) of the module text
    nz = pd.nz
    inv = np.where(nz, 1.0 / np.where(nz, a, 1.0), 0.0)
    t_psi = np.where(a > 0.0, tau_lo, tau_hi)
    t_phi = np.where(a > 0.0, tau_hi, tau_lo)
    alpha, beta = -b * inv, -f * inv
    psi = np.stack([alpha, beta, (t_psi - g) * inv], axis=-1)  # (N+1, n, 3)
    phi = np.stack([alpha, beta, (t_phi - g) * inv], axis=-1)

    # the inequalities that do not depend on K_{i+1}, all grid points at once:
    # psi_j - phi_k <= 0 (j != k), and the a_j = 0 joints' torque range
    off = ~np.eye(n, dtype=bool)
    pairs = _masked(psi[:, :, None, :] - phi[:, None, :, :], nz[:, :, None] & nz[:, None, :])[:, off]
    z_hi = _masked(np.stack([b, f, g - tau_hi], axis=-1), ~nz)
    z_lo = _masked(np.stack([-b, -f, tau_lo - g], axis=-1), ~nz)
    static = np.concatenate([pairs, z_hi, z_lo], axis=1)  # (N+1, K, 3)
    static_roots = _roots(static[..., 0], static[..., 1], static[..., 2]).reshape(n_grid + 1, -1)

    # those that do: psi_j - (hi^2 - v^2) / (2 Delta) <= 0 and (lo^2 - v^2) / (2 Delta) - phi_k <= 0
    c2 = 0.5 / dx
    brake = _masked(psi + np.array([c2, 0.0, 0.0]), nz)
    stall = _masked(np.array([-c2, 0.0, 0.0]) - phi, nz)
    dyn_rows = np.concatenate([brake, stall], axis=1)  # (N+1, 2n, 3)
    shift = np.concatenate([-nz.astype(float), nz.astype(float)], axis=1)  # times c2 hi^2 / c2 lo^2

    hi = np.zeros(n_grid + 1)
    lo = np.zeros(n_grid + 1)
    components = 1
    for i in range(n_grid, -1, -1):
        if i == n_grid:
            quads, roots = static[i], static_roots[i]
        else:
            d = dyn_rows[i].copy()
            d[:n, 2] += shift[i, :n] * (c2 * hi[i + 1] ** 2)
            d[n:, 2] += shift[i, n:] * (c2 * lo[i + 1] ** 2)
            quads = np.concatenate([static[i], d])
            roots = np.concatenate([static_roots[i], _scalar_roots(d.tolist())])
        l_i, h_i, c_i = _feasible_set(quads, roots, float(top[i]))
        if math.isnan(h_i):
            raise ValueError(
                f"the path cannot be followed to its end under these limits (margin {margin}): "
                f"no controllable velocity at x = {x[i]:.6g}"
            )
        hi[i], lo[i] = h_i, l_i
        components = max(components, c_i)
    u = (hi[1:] ** 2 - hi[:-1] ** 2) * c2
    seconds = time.perf_counter() - t0
    return ControllableVelocity(
        x0=float(x[0]), x1=float(x[-1]), dx=dx, hi=hi, lo=lo, u=u, cap=pd.cap, margin=margin, tau_lo=tau_lo,
        tau_hi=tau_hi, v_end=float(hi[-1]), components=components, seconds=seconds, dynamics=pd,
        _w=(hi * hi).tolist(),
    )


def optimal_time(cv: ControllableVelocity, accel_range: tuple[np.ndarray, np.ndarray] | None = None) -> float:
    """The time of the fastest motion from rest at ``x_start`` that stays within ``v_c``: a
    forward pass that accelerates as hard as the torque range allows (``accel_range``,
    by default ``cv``'s shrunk range), capped by ``v_c``.  With ``margin = 0`` this is
    the time-optimal (TOPP) time of the path on ``cv``'s grid.

    ``t = sum_i 2 Delta / (v_i + v_{i+1})`` (constant acceleration on each segment).
    """
    tau_lo, tau_hi = accel_range if accel_range is not None else (cv.tau_lo, cv.tau_hi)
    pd = cv.dynamics
    n = cv.n_segments
    v = np.zeros(n + 1)
    for i in range(n):
        _, u_hi = acceleration_range(pd, i, float(v[i]), tau_lo, tau_hi)
        w = v[i] ** 2 + 2.0 * cv.dx * u_hi if math.isfinite(u_hi) else math.inf
        v[i + 1] = min(math.sqrt(max(w, 0.0)), cv.hi[i + 1])
    seg = v[:-1] + v[1:]
    with np.errstate(divide="ignore"):
        return float(np.sum(2.0 * cv.dx / seg))
