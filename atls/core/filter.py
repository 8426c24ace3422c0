"""The ATLS filter: discrete-time variable-structure tracker, eqs. (17)-(31).

Gerelli & Guarino Lo Bianco, "Nonlinear Variable Structure Filter for the
Online Trajectory Scaling", IEEE TIE 56(10), 2009, Sec. III.

The filter knows nothing of robots: it turns a reference ``(r_k, rdot_k)`` and
this sample's bounds into the output ``(x_k, xdot_k, u_k)`` of a double
integrator (17) whose input ``u_k`` is chosen by the sliding-mode law C
(18)-(30).  What it shares with the other path filters (bound conditioning,
zero-range widening, the midpoint fallback, the velocity guard, the reference
hold, the state update) is in :mod:`atls.core.pathfilter`, whose constants it
re-exports.

What it guarantees
------------------
* ``xddot`` lies in the conditioned range ``[u_min, u_max]`` whenever that range
  is not empty (below); ``|xddot| <= ACCEL_LIMIT`` always.
* If ``xdot_k`` is in ``[v_min, v_max]``, so is ``xdot_{k+1}`` (to ``VEL_RTOL``
  relative), unless an acceleration range that excludes zero forces it out; if it
  is outside, the step pushes it back with the full acceleration or lands inside
  (requirement 3).  :func:`atls.core.pathfilter.keep_velocity` enforces this where law
  C's own landing is not precise enough (acceleration bounds 1e9 times apart).
* From rest, toward a constant reference, law C reaches ``x = r, xdot = 0`` in
  exactly the discrete minimum number of steps N* (the farthest reach in N steps
  is ``T sum_{k=1}^{N-1} min(v^+, k T U^+, (N-k) T |U^-|)``, computed exactly by
  :func:`atls.core.pathfilter.rest_to_rest_min_steps`) and holds it, when its state
  is exact.  The default, ``compensated=True`` (the state (17) in double-word
  arithmetic, :class:`atls.core.pathfilter.CompensatedState`), makes that hold in
  floating point: every move settles at N*, to ``1e-13 max(1, |r|)`` in ``x`` and
  in ``T xdot``.  ``compensated=False`` keeps the update (17) in plain doubles
  (bit for bit the results of atls 0.1): its rounding drifts by up to hundreds of
  ulps over a long move, law C, braking at ``U^-`` on the boundary of what it can
  still stop from, cannot correct the drift, and the landing then takes one step
  more (1.7 % of 100,000 long moves; never more than one step).
* The output never holds NaN or inf, and a step never raises on any float input.
  Why: every input is conditioned into a range where no intermediate
  quantity of (18)-(30) overflows: ``|u| in {0} U [U_TINY, ACCEL_LIMIT]``,
  ``T in [T_MIN, T_MAX]``, ``|rdot|, |v bounds| <= V_LIMIT`` or infinite (then
  handled without arithmetic), ``|y| <= FAR`` or the far rule, so that ``z`` (25)
  stays below about 1e218 and the products in (29) below 1e240; the state grows by
  at most ``T ACCEL_LIMIT`` per step from ``|x0|, |xdot0| <= STATE_LIMIT``, so it
  would need more than 1e60 steps to leave that range.

Degenerate inputs, each with one defined behaviour
--------------------------------------------------
* ``v_max = +inf`` (a path point where every Gamma'_i = 0) or ``v_min = -inf``,
  or a finite velocity bound beyond ``+-V_LIMIT``: no velocity bound on that side;
  z^+ = -inf (resp. z^- = +inf), so (26) does not clip on that side.
* ``v_max < v_min`` (empty velocity range): ``v_max`` is raised to ``v_min``
  (never a negative path velocity when ``v_min = 0``).
* Acceleration range that excludes zero (``u_max <= 0`` or ``u_min >= 0``,
  with ``u_min <= u_max``; gravity can do this): the law C needs
  ``U^- < 0 < U^+``, so it is evaluated with the range widened to contain zero
  by ``ZERO_MARGIN`` times the range's magnitude, and its output is clipped
  back into ``[u_min, u_max]`` (the velocity bound may then be crossed: the
  range forces it).
* Infeasible acceleration range (``u_max < u_min``: no input satisfies both
  torque bounds; path tracking is lost whatever is done): ``u`` is the
  midpoint ``(u_min + u_max) / 2`` (it spreads the violation evenly over the
  two bounds), clipped so that the next velocity stays in ``[v_min, v_max]``,
  and to ``+-ACCEL_LIMIT``.  The step reports ``infeasible=True``.
* Infinite acceleration bound: it stands for ``+-max(ACCEL_CAP, M)``, ``M`` the
  larger magnitude of the sample's finite acceleration bounds (so
  ``[1e12, inf]`` gives ``xddot = 1e12``, and ``[-inf, inf]`` is ``+-1e9``).
  Finite acceleration bounds beyond ``+-ACCEL_LIMIT`` are clipped there.
* A reference farther than ``FAR`` from x (where ``y / T`` would overflow):
  the filter heads for it at the velocity bound on its side, as fast as the
  acceleration bounds allow.
* NaN in a bound, or a velocity bound infinite on the wrong side
  (``v_min = +inf``, ``v_max = -inf``, or beyond ``+-V_LIMIT`` on that side):
  that bound keeps the value it had at the previous step (initially:
  ``u_min = u_max = 0``, ``v_min = -inf``, ``v_max = +inf``, so the filter coasts
  until a finite bound arrives).
* An acceleration bound of magnitude below ``U_TINY`` counts as zero (the
  range-excludes-zero rule applies): ``T U`` would underflow.
* NaN or inf in ``r`` or ``rdot``: the reference is extrapolated from the
  last finite sample at its (piecewise constant) velocity,
  ``r = r_prev + T rdot_prev``; before any finite sample it is the filter's own
  state ``(x_k, 0)``.  A finite ``|rdot| > V_LIMIT`` is clipped to ``V_LIMIT``.
* Arguments: ``r``, ``rdot`` and the four bounds are real numbers (float, int,
  numpy scalars: anything with ``__float__`` or ``__index__``), else TypeError;
  ``bounds`` is an iterable of exactly four, else TypeError.  A step that raises
  leaves the filter unchanged.  ``T`` outside ``[T_MIN, T_MAX]``, and ``x0``,
  ``xdot0`` not finite or beyond ``STATE_LIMIT``, raise ValueError at
  construction (and in ``reset``).

The two cores
-------------
:class:`PyCore` is the reference; ``atls/core/_cfilter.c`` is the same arithmetic in C,
operation for operation, compiled with ``-ffp-contract=off`` (a fused
multiply-add changes the rounding).  ``IMPLEMENTATION`` says which one
:class:`ATLSFilter` uses.  The C core is used when it imports, carries this
module's ``CORE_VERSION`` and :mod:`atls.core.pathfilter`'s constants, and reproduces
the Python core's bits on a short check script, run once on first use (the first filter
built or the first read of ``IMPLEMENTATION``); otherwise a
:class:`CoreFallbackWarning` says why (``C_CORE_PROBLEM``) and the Python core
is used.  ``ATLS_PURE_PYTHON=1`` selects
the Python core without a warning.
"""

from __future__ import annotations

import math
import numbers
from typing import NamedTuple

from atls.core import compiled, pathfilter
from atls.core.pathfilter import (ACCEL_CAP, ACCEL_LIMIT, FAR, STATE_LIMIT, T_MAX, T_MIN, U_TINY, V_LIMIT, VEL_RTOL,
                                  ZERO_MARGIN, BoundConditioner, CompensatedState, PathState, ReferenceHold,
                                  StateReadout, far_input, keep_velocity, midpoint_input, widen_to_zero)

__all__ = ["ATLSFilter", "Bounds", "Sample", "ACCEL_CAP", "ACCEL_LIMIT", "ZERO_MARGIN", "U_TINY", "V_LIMIT",
           "STATE_LIMIT", "T_MIN", "T_MAX", "VEL_RTOL", "FAR", "control_law", "PyCore", "IMPLEMENTATION",
           "C_CORE_PROBLEM", "CORE_VERSION", "CoreFallbackWarning"]

CORE_VERSION = 2
"""The version of the step's arithmetic; ``atls/core/_cfilter.c`` carries the same number."""

_INF = math.inf


class Bounds(NamedTuple):
    """Bounds of one sample: ``u_min <= xddot <= u_max``, ``v_min <= xdot <= v_max`` (16)."""

    u_min: float
    u_max: float
    v_min: float
    v_max: float


class Sample(NamedTuple):
    """The filter output at instant k: ``x_k``, ``xdot_k`` and ``u_k = xddot_k``.

    ``infeasible`` is True when the acceleration range was empty
    (``u_max < u_min``) and the midpoint fallback was used.
    """

    x: float
    xdot: float
    xddot: float
    infeasible: bool = False


def control_law(
    y: float, ydot: float, rdot: float, u_min: float, u_max: float, v_min: float, v_max: float, T: float
) -> float:
    """The variable-structure law C, eqs. (18)-(30), for ``u_min < 0 < u_max``.

    ``y = x - r``, ``ydot = xdot - rdot`` with ``rdot`` already saturated by (31).
    ``u_min``, ``u_max``: the acceleration bounds [path units/s^2]; ``v_min``, ``v_max``: the velocity
    bounds [path units/s], ``+-inf`` for none on that side; ``T``: the sampling time [s].
    Returns ``u_k`` in ``[u_min, u_max]`` [path units/s^2].
    """
    if y > FAR or y < -FAR:
        return far_input(y, ydot, rdot, u_min, u_max, v_min, v_max, T)
    # eqs. (20)-(21): z^+ is the transformed upper velocity bound.
    if v_max == _INF:
        z_plus = -_INF
    else:
        zd_plus = -(v_max - rdot) / (T * u_min)
        c = math.ceil(zd_plus)
        z_plus = -c * (zd_plus - (c - 1) * 0.5)
    # eqs. (22)-(23)
    if v_min == -_INF:
        z_minus = _INF
    else:
        zd_minus = (v_min - rdot) / (T * u_max)
        c = math.ceil(-zd_minus)
        z_minus = c * (-zd_minus - (c - 1) * 0.5)
    # eq. (24); s == 0 belongs to the left side, and step 6 must use the same side.
    s = y / T + ydot * 0.5
    right = s > 0.0
    if right:
        alpha, beta = u_max, u_min
    else:
        alpha, beta = u_min, u_max
    z = abs(s) / (T * alpha)  # eq. (25)
    gamma = z_plus if z < z_plus else (z_minus if z > z_minus else z)  # eq. (26)
    abs_gamma = abs(gamma)
    m = math.floor((1.0 + math.sqrt(1.0 + 8.0 * abs_gamma)) * 0.5)  # eq. (27), a floor
    half_m1 = (m - 1) * 0.5
    if gamma > 0.0:
        zt = -gamma / m - half_m1  # eq. (28)
    elif gamma < 0.0:
        zt = -gamma / m + half_m1
    else:
        zt = 0.0
    w = ydot / (T * abs(alpha))
    if (right and w <= zt) or (not right and w >= zt):  # eq. (29)
        zdot = w
    else:
        abs_beta = abs(beta)
        zdot = ydot / (T * abs_beta) + (half_m1 + abs_gamma / m) * (alpha + beta) / abs_beta
    sigma = zdot - zt  # eq. (19)
    # eq. (18)
    if sigma >= 0.0:
        return u_min * (sigma if sigma < 1.0 else 1.0)
    return -u_max * (sigma if sigma > -1.0 else -1.0)


def _arg(v) -> float:
    """A step argument as a float, accepting what the C core's ``PyFloat_AsDouble`` accepts."""
    t = type(v)
    if t is float:
        return v
    if hasattr(t, "__float__") or hasattr(t, "__index__"):
        return float(v)
    raise TypeError(f"must be real number, not {t.__name__}")


class PyCore(StateReadout):
    """The filter's state and step in pure Python (the reference implementation).

    :mod:`atls.core._cfilter` holds the same arithmetic in C, operation for operation
    (the tests check that both give identical bits); :class:`ATLSFilter` uses
    the C core when it is built, this one otherwise.  ``compensated`` selects
    :class:`atls.core.pathfilter.CompensatedState` for the state (17).
    """

    __slots__ = ("T", "state", "ref", "bounds")

    def __init__(self, T: float, x0: float, xdot0: float, sample_type=None, compensated: bool = True) -> None:
        self.T = _arg(T)
        self.state = CompensatedState() if compensated else PathState()
        self.ref = ReferenceHold()
        self.bounds = BoundConditioner()
        self.reset(x0, xdot0)

    def reset(self, x0: float, xdot0: float) -> None:
        """Set the state to ``x0`` [path units], ``xdot0`` [path units/s] (real numbers, else TypeError) and
        forget the reference and bound history."""
        self.state.reset(_arg(x0), _arg(xdot0))
        self.ref.reset()
        self.bounds.reset()

    def step(self, r: float, rdot: float, bounds: Bounds, /) -> Sample:
        """One sample: the reference ``r`` [path units], ``rdot`` [path units/s] held and saturated (31), the
        ``bounds`` ``(u_min, u_max, v_min, v_max)`` conditioned, law C (18)-(30), then the update (17).
        Returns the :class:`Sample` of instant k (the state before the update); TypeError, changing
        nothing, for a non-real argument or ``bounds`` of other than four values."""
        # every argument converted before anything changes: a step that raises changes nothing
        if type(r) is not float:
            r = _arg(r)
        if type(rdot) is not float:
            rdot = _arg(rdot)
        if not isinstance(bounds, tuple):
            bounds = tuple(bounds)
        if len(bounds) != 4:
            raise TypeError("bounds must hold 4 values (u_min, u_max, v_min, v_max)")
        b0, b1, b2, b3 = bounds
        if type(b0) is not float:
            b0 = _arg(b0)
        if type(b1) is not float:
            b1 = _arg(b1)
        if type(b2) is not float:
            b2 = _arg(b2)
        if type(b3) is not float:
            b3 = _arg(b3)
        T = self.T
        st = self.state
        x = st.x
        xdot = st.xdot
        r, rdot = self.ref(r, rdot, x, T)
        u_min, u_max, v_min, v_max = self.bounds(b0, b1, b2, b3)
        # eq. (31)
        if rdot > v_max:
            rdot = v_max
        elif rdot < v_min:
            rdot = v_min
        y, ydot = st.error(r, rdot)
        infeasible = False
        if u_min < 0.0 < u_max:
            u = control_law(y, ydot, rdot, u_min, u_max, v_min, v_max, T)
            u = keep_velocity(u, xdot, rdot, u_min, u_max, v_min, v_max, T)
        elif u_min <= u_max:
            lo, hi = widen_to_zero(u_min, u_max)
            u = control_law(y, ydot, rdot, lo, hi, v_min, v_max, T)
            u = u_min if u < u_min else (u_max if u > u_max else u)
            u = keep_velocity(u, xdot, rdot, u_min, u_max, v_min, v_max, T)
        else:
            infeasible = True
            u = midpoint_input(u_min, u_max, xdot, v_min, v_max, T)
        st.advance(u, T)  # eq. (17)
        return Sample(x, xdot, u, infeasible)


class CoreFallbackWarning(compiled.FallbackWarning):
    """The C core was expected but is not used; the (identical, slower) Python core runs."""


def _same_bits(a, b) -> bool:
    return all(u.hex() == v.hex() for u, v in zip(a, b))


def _check_script():
    """A short input script through every branch: the first-use check of the C core."""
    nan = math.nan
    script = [(1.0, 0.0, (-2.0, 1.0, 0.0, 0.5))] * 40
    script += [(1.0 + 0.01 * k, 0.3, (-0.7 - 0.01 * k, 2.1, -0.2, 0.9)) for k in range(40)]
    script += [(nan, 0.1, (0.5, 3.0, 0.0, 2.0)), (2.0, nan, (-3.0, -0.5, nan, 1.0)),
               (2.0, 0.2, (2.0, -1.0, 0.0, 1.0)), (1e120, 1e120, (-math.inf, math.inf, 1e306, -1e306)),
               (-3.0, 1e300, (-1e-8, math.inf, -1.0, 0.4)), (0.5, 0.1, (1e-200, 1e12, -math.inf, math.inf))]
    script += [(0.3, 0.0, (-1.5, 0.8, 0.0, 1.2))] * 20
    return script


def _cores_agree(core) -> bool:
    try:
        return _run_check(core)
    except Exception:  # noqa: BLE001 - a core that raises on the check script is not usable either
        return False


def _run_check(core) -> bool:
    for compensated in (False, True):
        c, p = core(1e-3, 0.1, 0.2, Sample, compensated), PyCore(1e-3, 0.1, 0.2, Sample, compensated)
        for r, rdot, b in _check_script():
            sc, sp = c.step(r, rdot, b), p.step(r, rdot, b)
            if not (_same_bits(sc[:3], sp[:3]) and sc[3] == sp[3]):
                return False
        if not _same_bits((c.x, c.xdot), (p.x, p.xdot)):
            return False
    return True


_C_CONSTANTS = ("ACCEL_CAP", "ACCEL_LIMIT", "U_TINY", "ZERO_MARGIN", "V_LIMIT", "VEL_RTOL", "FAR")


def _load_core():
    """``(core class, implementation name, problem)``: the C core when it is usable (:func:`compiled.load_core`)."""
    return compiled.load_core("core._cfilter", "CORE_VERSION", CORE_VERSION,
                              {k: getattr(pathfilter, k) for k in _C_CONSTANTS}, _cores_agree, "Core", PyCore,
                              "atls.core._cfilter")


# IMPLEMENTATION, C_CORE_PROBLEM (and _Core): plain module attributes once the check has run, on the
# first call of _settled() or the first read of one of them (atls.core.compiled.settle)
_settled, __getattr__ = compiled.settled_on_first_use(
    globals(), ("_Core", "IMPLEMENTATION", "C_CORE_PROBLEM"), _load_core,
    "the ATLS filter uses its pure-Python core", CoreFallbackWarning)


def _real(name: str, value, limit: float = _INF) -> float:
    """``value`` as a float when it is a finite real number of magnitude at most ``limit``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    v = float(value)
    if abs(v) > limit:
        raise ValueError(f"{name} must be at most {limit:g} in magnitude, got {value!r}")
    return v


class ATLSFilter:
    """Minimum-time, dead-beat tracker of ``r(t)`` under time-varying bounds (17)-(31).

    >>> f = ATLSFilter(T=1e-3)
    >>> s = f.step(1.0, 0.0, Bounds(-2.0, 1.0, 0.0, 0.5))
    >>> (s.x, s.xdot, s.xddot)
    (0.0, 0.0, 1.0)

    ``step(r, rdot, bounds)`` returns the sample for instant k and advances the
    state to k+1 by (17); ``x``, ``xdot`` and ``state`` read the state,
    ``reset`` sets it.  The module docstring lists the guarantees and the
    behaviour on degenerate inputs.  ``implementation`` is ``"C"`` (the compiled
    core, the default when built) or ``"Python"``.

    ``compensated=True`` (the default) keeps the state (17) in double-word arithmetic
    (:class:`atls.core.pathfilter.CompensatedState`): the discrete minimum number of
    steps is then met on every move; ``compensated=False``, the update in plain
    doubles, lands one step late on some long moves (see the module docstring).
    """

    def __init__(self, T: float, x0: float = 0.0, xdot0: float = 0.0, *, compensated: bool = True,
                 pure_python: bool = False) -> None:
        ok = isinstance(T, numbers.Real) and not isinstance(T, bool) and T_MIN <= T <= T_MAX
        if not ok:
            raise ValueError(f"T must be a sampling time in [{T_MIN:g}, {T_MAX:g}] s, got {T!r}")
        t = float(T)
        self.T = t
        core = PyCore if pure_python else _settled()[0]
        self.implementation = "Python" if core is PyCore else "C"
        self.compensated = bool(compensated)
        self._core = core(t, _real("x0", x0, STATE_LIMIT), _real("xdot0", xdot0, STATE_LIMIT), Sample,
                          self.compensated)
        # the core's step, bound once: no Python frame between the caller and the core
        self.step = self._core.step

    def reset(self, x0: float = 0.0, xdot0: float = 0.0) -> None:
        """Set the state ``(x_k, xdot_k)`` to ``x0`` [path units], ``xdot0`` [path units/s] and forget the
        reference and bound history; ValueError when either is not finite or beyond ``STATE_LIMIT``."""
        self._core.reset(_real("x0", x0, STATE_LIMIT), _real("xdot0", xdot0, STATE_LIMIT))

    @property
    def x(self) -> float:
        """The path position ``x_k`` [path units] that the next ``step`` starts from."""
        return self._core.x

    @property
    def xdot(self) -> float:
        """The path velocity ``xdot_k`` [path units/s] that the next ``step`` starts from."""
        return self._core.xdot

    @property
    def state(self) -> tuple[float, float]:
        """The state ``(x_k, xdot_k)`` that the next ``step`` starts from."""
        return (self._core.x, self._core.xdot)

    def step(self, r: float, rdot: float, bounds: Bounds, /) -> Sample:  # replaced per instance
        """One sample: law C (18)-(30) with (31), then the state update (17).

        ``r``, ``rdot``: the reference position [path units] and velocity [path units/s]; ``bounds``:
        this sample's ``(u_min, u_max, v_min, v_max)`` (16) [path units/s^2, path units/s].  Returns the
        :class:`Sample` ``(x_k, xdot_k, u_k)`` of instant k, the state before the update."""
        return self._core.step(r, rdot, bounds)
