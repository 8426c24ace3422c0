"""Time-laws ``r(t)`` with ``rdot(t)`` and ``rddot(t)``, eq. (2): the nominal, possibly
unfeasible, longitudinal time-law that the scaler filters.

Both kinds are data: a piecewise polynomial (the paper's eq. (32) is one) and a
trapezoidal velocity profile.  After its last segment a time-law holds its end value.
"""

from __future__ import annotations

import bisect
import math
from typing import Protocol, Sequence

from atls.core.errors import ParamError
from atls.core.registry import Registry

__all__ = ["TimeLaw", "PiecewisePolynomial", "Trapezoidal", "TimeLawInverse", "paper_timelaw", "KINDS"]


class TimeLaw(Protocol):
    """What a time-law is: ``r(t)`` [path units] with its derivatives, from ``r(0)`` to ``r_end``
    reached at ``t_end`` [s] and held there."""

    t_end: float
    """Time at which ``r`` reaches its final value."""
    r_end: float
    value_keys: tuple[str, ...]
    """The parameters that set the values of ``r`` (named when ``r`` goes back or misses the path's
    ends); optional, a plugin's time-law may leave it out."""

    def evaluate(self, t: float) -> tuple[float, float, float]:
        """``(r(t), rdot(t), rddot(t))``."""
        ...


class PiecewisePolynomial:
    """``r(t) = scale * sum_j c[i][j] (t' - b_i)^j`` on ``[b_i, b_{i+1})``, ``t' = t / time_scale``.

    ``breaks`` has one entry more than ``coefficients``.  ``rdot`` may jump at a
    break (the paper's (32) jumps at t = 6 s); it is right-continuous.
    ``time_scale < 1`` plays the law faster.  Before ``breaks[0]`` r is held at
    its first value, after ``breaks[-1]`` at its last value.
    """

    value_keys = ("coefficients", "scale")

    def __init__(
        self,
        breaks: Sequence[float],
        coefficients: Sequence[Sequence[float]],
        scale: float = 1.0,
        time_scale: float = 1.0,
    ) -> None:
        if len(coefficients) == 0:
            raise ParamError("coefficients", "must be a non-empty list of segments (lists of numbers)")
        if len(breaks) != len(coefficients) + 1:
            raise ParamError("breaks", f"must have exactly one entry more than coefficients ({len(breaks)} breaks, "
                             f"{len(coefficients)} segments)")
        if any(b1 <= b0 for b0, b1 in zip(breaks, breaks[1:])):
            raise ParamError("breaks", "must be strictly increasing")
        if not (time_scale > 0 and math.isfinite(time_scale)):
            raise ParamError("time_scale", "must be a finite positive number")
        self.breaks = [float(b) for b in breaks]
        self.coefficients = [[float(c) * scale for c in seg] for seg in coefficients]
        self.time_scale = float(time_scale)
        self.t_end = self.breaks[-1] * self.time_scale
        self.r_end = self._poly(len(self.coefficients) - 1, self.breaks[-1] - self.breaks[-2])[0]
        self.r_start = self._poly(0, 0.0)[0]

    def _poly(self, i: int, tau: float) -> tuple[float, float, float]:
        r = rd = rdd = 0.0
        p = 1.0  # tau**j
        c = self.coefficients[i]
        for j, cj in enumerate(c):
            r += cj * p
            if j >= 1:
                rd += j * cj * (tau ** (j - 1))
            if j >= 2:
                rdd += j * (j - 1) * cj * (tau ** (j - 2))
            p *= tau
        return r, rd, rdd

    def evaluate(self, t: float) -> tuple[float, float, float]:
        """``(r(t), rdot(t), rddot(t))`` at ``t`` [s] (path units, /s, /s^2); held at ``r_end`` after."""
        s = self.time_scale
        tt = t / s
        if tt >= self.breaks[-1]:
            return self.r_end, 0.0, 0.0
        if tt < self.breaks[0]:
            return self.r_start, 0.0, 0.0
        i = bisect.bisect_right(self.breaks, tt) - 1
        r, rd, rdd = self._poly(i, tt - self.breaks[i])
        return r, rd / s, rdd / (s * s)


class Trapezoidal:
    """Rest-to-rest trapezoidal velocity profile from ``start`` to ``end``.

    Accelerates at ``accel`` to ``velocity``, cruises, decelerates at ``decel``
    (default ``accel``); a triangle when the distance is too short to cruise.
    Starts at ``t_start``.
    """

    value_keys = ("start", "end")

    def __init__(
        self,
        end: float,
        velocity: float,
        accel: float,
        start: float = 0.0,
        decel: float | None = None,
        t_start: float = 0.0,
    ) -> None:
        decel = accel if decel is None else decel
        for name, v in (("velocity", velocity), ("accel", accel), ("decel", decel)):
            if not v > 0:
                raise ParamError(name, f"must be > 0, got {v}")
        if not end > start:  # a relation of two keys: the error is the section's
            raise ValueError(f"end ({end}) must be greater than start ({start})")
        self.start, self.end = float(start), float(end)
        d = self.end - self.start
        v = float(velocity)
        # distance of the two ramps at the cruise speed v
        if v * v / (2 * accel) + v * v / (2 * decel) > d:
            v = math.sqrt(2 * d * accel * decel / (accel + decel))
        self.v, self.a, self.dec = v, float(accel), float(decel)
        self.t0 = float(t_start)
        self.t1 = v / accel
        self.t3 = v / decel
        self.t2 = (d - v * v / (2 * accel) - v * v / (2 * decel)) / v
        self.t_end = self.t0 + self.t1 + self.t2 + self.t3
        self.r_end = self.end

    def evaluate(self, t: float) -> tuple[float, float, float]:
        """``(r(t), rdot(t), rddot(t))`` at ``t`` [s] (path units, /s, /s^2); held at ``end`` after."""
        if t >= self.t_end:
            return self.end, 0.0, 0.0
        tau = t - self.t0
        if tau <= 0.0:
            return self.start, 0.0, 0.0
        if tau < self.t1:
            return self.start + 0.5 * self.a * tau * tau, self.a * tau, self.a
        tau -= self.t1
        x1 = self.start + 0.5 * self.a * self.t1 * self.t1
        if tau < self.t2:
            return x1 + self.v * tau, self.v, 0.0
        tau -= self.t2
        x2 = x1 + self.v * self.t2
        if tau < self.t3:
            return x2 + self.v * tau - 0.5 * self.dec * tau * tau, self.v - self.dec * tau, -self.dec
        return self.end, 0.0, 0.0


def paper_timelaw(time_scale: float = 1.0) -> PiecewisePolynomial:
    """Eq. (32): ``pi/12 t^2`` on [0, 2], ``pi/3 (t - 1)`` on [2, 6], ``pi/6 (t + 4)`` on [6, 8] [rad],
    its time stretched by ``time_scale`` (2: twice as slow)."""
    return PiecewisePolynomial(
        breaks=[0.0, 2.0, 6.0, 8.0],
        coefficients=[[0.0, 0.0, 1.0 / 12.0], [1.0 / 3.0, 1.0 / 3.0], [5.0 / 3.0, 1.0 / 6.0]],
        scale=math.pi,
        time_scale=time_scale,
    )


class TimeLawInverse:
    """``tau(x) = sup{tau in [0, t_end] : r(tau) <= x}`` for a nondecreasing time-law,
    with ``(rdot, rddot)`` there: the velocity profile over the path.

    Calls are expected with nondecreasing x (the path never runs back), so the
    search starts from the last answer: a bracket grown by doubling, then
    Newton steps kept inside it (bisection where Newton would leave it or
    ``rdot = 0``).  Typically two or three evaluations of r per call.
    """

    def __init__(self, timelaw: TimeLaw, T: float) -> None:
        self.timelaw = timelaw
        self.t_end = float(timelaw.t_end)
        self.r_end = float(timelaw.r_end)
        self.step0 = float(T)
        self.tol = 1e-12 * max(1.0, self.t_end)
        self.reset()

    def reset(self) -> None:
        """Start again at ``tau = 0`` (before a new run)."""
        self.tau = 0.0

    def __call__(self, x: float) -> tuple[float, float, float]:
        """``(tau, v_p, a_p)`` at path position x."""
        ev = self.timelaw.evaluate
        t_end = self.t_end
        if x >= self.r_end:
            self.tau = t_end
            return t_end, 0.0, 0.0
        lo = self.tau
        r_lo, rd_lo, rdd_lo = ev(lo)
        if r_lo > x:  # x went back (not expected): restart from the beginning
            lo = 0.0
            r_lo, rd_lo, rdd_lo = ev(lo)
            if r_lo > x:
                self.tau = 0.0
                return 0.0, rd_lo, rdd_lo
        # bracket [lo, hi] with r(lo) <= x < r(hi)
        step = self.step0
        if rd_lo > 0.0:
            step = max(step, 2.0 * (x - r_lo) / rd_lo)
        hi = min(lo + step, t_end)
        r_hi, rd_hi, rdd_hi = ev(hi)
        while r_hi <= x and hi < t_end:
            lo, r_lo, rd_lo, rdd_lo = hi, r_hi, rd_hi, rdd_hi
            step *= 2.0
            hi = min(lo + step, t_end)
            r_hi, rd_hi, rdd_hi = ev(hi)
        if r_hi <= x:  # r reaches x only at its end
            self.tau = t_end
            return t_end, 0.0, 0.0
        # Newton inside the bracket from the side with the larger slope
        tau, r_c, rd_c, rdd_c = (lo, r_lo, rd_lo, rdd_lo) if rd_lo >= rd_hi else (hi, r_hi, rd_hi, rdd_hi)
        for _ in range(100):
            nxt = tau + (x - r_c) / rd_c if rd_c > 0.0 else math.nan
            if not lo < nxt < hi:
                nxt = 0.5 * (lo + hi)
            tau = nxt
            r_c, rd_c, rdd_c = ev(tau)
            if r_c <= x:
                lo, r_lo, rd_lo, rdd_lo = tau, r_c, rd_c, rdd_c
            else:
                hi, r_hi, rd_hi, rdd_hi = tau, r_c, rd_c, rdd_c
            if abs(r_c - x) <= 1e-14 * max(1.0, abs(x)) and rd_c > 0.0:
                break  # a simple crossing, found to rounding
            if hi - lo <= self.tol:
                # converged by bracketing (a plateau or a kink): take the right-hand
                # values, which are the ones the motion continues with
                tau, r_c, rd_c, rdd_c = hi, r_hi, rd_hi, rdd_hi
                break
        self.tau = lo
        return tau, rd_c, rdd_c


def _builtin_kinds(registry: Registry) -> None:
    registry.add("piecewise_polynomial", PiecewisePolynomial)
    registry.add("trapezoidal", Trapezoidal)


KINDS = Registry("time-law kind", "atls.core.timelaws", _builtin_kinds)
"""Time-law kinds by name: the built-ins, ``atls.core.timelaws`` entry points, ``module:attribute``
references.  A kind is a class whose constructor's parameters are the ``[timelaw]`` keys."""
