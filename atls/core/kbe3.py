"""The third-order KBE: the bounds of the third-order filter (:class:`atls.core.filter3.Bounds3`) at the state
``(x, xdot, xddot)`` and the measured joint state.

It holds a second-order :class:`~atls.core.bounds.KBE` (eqs. (9)-(15), any evaluator: numpy's or the lean
cycle's compiled one) for ``(U^-, U^+, xdot^+)`` from the torque (6) and velocity (7) bounds, so that with
those alone its bounds are the KBE's bits, and intersects them with the bounds of its
:class:`~atls.core.constraints.Constraint3` on top (acceleration, jerk, torque rate, tool speed, ...).

Per evaluation the path is evaluated once (the KBE's path is a view that writes ``[Gamma, ..., Gamma''']``
into :attr:`KBE3.g3` and hands the KBE the first three rows), the RNEA derivatives at most once and only
when a constraint asks for them, and nothing is allocated but what the dynamics returns.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from atls.core.bounds import KBE, CTTerms, Evaluator, lower_bound, upper_bound
from atls.core.constraints import Constraint3
from atls.core.dynamics import Dynamics, Limits
from atls.core.filter3 import Bounds3
from atls.core.paths import GeometricPath, derivatives_of, require_derivatives

__all__ = ["KBE3", "Given3", "PathView3"]

_INF = math.inf


class PathView3:
    """The path as the second-order KBE sees it inside a :class:`KBE3`: ``evaluate(x, out)`` writes the four
    rows ``[Gamma, Gamma', Gamma'', Gamma''']`` of ``path.evaluate3`` into ``g3`` and copies the first three
    (the same bits as ``path.evaluate``) into ``out``, so that the KBE and the third-order constraints share
    one path evaluation.  On a path without ``Gamma'''`` its row of ``g3`` stays NaN (unknown)."""

    def __init__(self, path: GeometricPath, g3: np.ndarray) -> None:
        self.path, self.g3 = path, g3
        self.n, self.x_start, self.x_end = path.n, path.x_start, path.x_end
        self._head = g3[:3]
        if derivatives_of(path) >= 3 and callable(getattr(path, "evaluate3", None)):
            self._fill, self._into = path.evaluate3, g3  # type: ignore[attr-defined]
        else:
            g3[3] = math.nan
            self._fill, self._into = path.evaluate, self._head

    def evaluate(self, x: float, out: np.ndarray) -> np.ndarray:
        """Write ``[Gamma(x), Gamma'(x), Gamma''(x)]`` at ``x`` [path units] into ``out`` (shape ``(3, n)``) and
        all four rows into ``g3``; returns ``out``."""
        self._fill(x, self._into)
        np.copyto(out, self._head)
        return out


class Given3:
    """What the third-order constraints read at one :meth:`KBE3.evaluate`
    (:class:`~atls.core.constraints.ConstraintInput3`): the state, the path terms ``g`` (the KBE3's ``g3``),
    ``qdot_d``, ``qddot_d``, the KBE's ``b1``, ``b2`` (10)-(11) and the dynamics, with the RNEA derivatives
    and the jerk drift computed at most once an evaluation, on first use (:meth:`start` forgets them)."""

    def __init__(self, dynamics: Dynamics, g3: np.ndarray) -> None:
        n = g3.shape[1]
        self.dynamics, self.g = dynamics, g3
        self._gamma0, self._gamma2, self._gamma3 = g3[0], g3[2], g3[3]  # row views, made once
        self.x = self.xdot = self.xddot = 0.0
        self.q = self.qdot = self.qdot_d = self.b1 = self.b2 = np.zeros(n)
        self.qddot_d = np.zeros(n)
        self._drift = np.zeros(n)
        self._t = np.zeros(n)
        self._derivatives: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._drift_done = False

    def start(self, x: float, xdot: float, xddot: float, q: np.ndarray, qdot: np.ndarray, terms: CTTerms) -> None:
        """A new evaluation at the path state ``x``, ``xdot``, ``xddot`` [path units, /s, /s^2] and the measured
        ``q``, ``qdot``, with the KBE's ``terms`` of that state: ``qddot_d = Gamma' xddot + Gamma'' xdot^2`` (4)
        is computed, the shared terms forgotten."""
        self.x, self.xdot, self.xddot, self.q, self.qdot = x, xdot, xddot, q, qdot
        g = terms.g
        self.qdot_d, self.b1, self.b2 = terms.qdot_d, terms.b1, terms.b2
        a, t = self.qddot_d, self._t
        np.multiply(g[2], xdot * xdot, out=a)  # the order of joint_reference's qddot_d: the same bits
        np.multiply(g[1], xddot, out=t)
        a += t
        self._derivatives = None
        self._drift_done = False

    def rnea_derivatives(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(dtau/dq, dtau/dqdot, M)`` at the reference ``(Gamma, qdot_d, qddot_d)``, by the dynamics'
        ``rnea_derivatives`` (once an evaluation)."""
        if self._derivatives is None:
            self._derivatives = self.dynamics.rnea_derivatives(  # type: ignore[attr-defined]  # checked in needs
                self._gamma0, self.qdot_d, self.qddot_d)
        return self._derivatives

    def qdddot_drift(self) -> np.ndarray:
        """``3 Gamma'' xdot xddot + Gamma''' xdot^3``, the joint jerk of the reference at ``xdddot = 0``
        [joint units/s^3] (once an evaluation)."""
        if not self._drift_done:
            xdot = self.xdot
            np.multiply(self._gamma2, 3.0 * xdot * self.xddot, out=self._drift)
            np.multiply(self._gamma3, xdot * xdot * xdot, out=self._t)
            self._drift += self._t
            self._drift_done = True
        return self._drift


def _split(constraints: tuple[Constraint3, ...]) -> tuple[tuple, tuple[Constraint3, ...]]:
    """The second-order constraints (:class:`JointTorque3`, :class:`JointVelocity3`, anything with
    ``second_order()``) as the KBE's, and the others."""
    second = tuple(c.second_order() for c in constraints if callable(getattr(c, "second_order", None)))
    return second, tuple(c for c in constraints if not callable(getattr(c, "second_order", None)))


class KBE3:
    """The third-order KBE for one robot, path, limits and controller gains:
    ``evaluate(x, xdot, xddot, q, qdot)`` is the :class:`~atls.core.filter3.Bounds3` ``(max u_min, min u_max,
    0, min v_max, max j_min, min j_max)`` of the second-order KBE's ``(U^-, U^+, xdot^+)`` (eqs. (9)-(15), jerk
    unbounded) and of each of its ``constraints``, intersected as the KBE does (NaN kept).

    ``constraints``: the :class:`~atls.core.constraints.Constraint3` on top.  The second-order ones among them
    (:class:`~atls.core.constraints.JointTorque3`, :class:`~atls.core.constraints.JointVelocity3`) become the
    KBE's constraints; where there are none, the KBE's are its defaults, the torque bounds of ``limits`` shrunk
    by ``torque_margin`` and the velocity bounds (as in the KBE, ``torque_margin`` shapes the defaults only).
    ``evaluator`` is the KBE's (:class:`~atls.core.bounds.KBE`); :meth:`using` builds the same KBE3 with another.

    ``kbe`` is that KBE (its path is ``view``, a :class:`PathView3`), ``g3`` the path terms
    ``[Gamma, Gamma', Gamma'', Gamma''']`` at the last evaluation's ``x`` (row 3 NaN on a path without
    ``Gamma'''``) and ``given`` what the constraints read (:class:`Given3`).

    Construction checks that the path provides the derivative the constraints need
    (:func:`~atls.core.paths.require_derivatives`, naming the path kind ``path_kind``; the path's class
    when ``None``) and that the dynamics has the methods in their ``needs`` (a TypeError naming them).
    """

    def __init__(
        self,
        dynamics: Dynamics,
        path: GeometricPath,
        limits: Limits,
        kp: np.ndarray,
        kv: np.ndarray,
        torque_margin: float = 0.0,
        *,
        constraints: tuple[Constraint3, ...] = (),
        evaluator: Callable[[KBE], Evaluator] | None = None,
        path_kind: str | None = None,
    ) -> None:
        self._args = (dynamics, path, limits, kp, kv, torque_margin)
        self._constraints = tuple(constraints)
        self.path, self.path_kind = path, path_kind
        second, top = _split(self._constraints)
        self.constraints: tuple[Constraint3, ...] = top
        third = [c.kind for c in top if c.order >= 3]
        if third:
            require_derivatives(path, 3, path_kind,
                                f"the third-order KBE (its constraint{'s' * (len(third) > 1)} {', '.join(third)})")
        missing = sorted({n for c in top for n in c.needs if not callable(getattr(dynamics, n, None))})
        if missing:
            users = sorted({c.kind for c in top if set(c.needs) & set(missing)})
            raise TypeError(f"the KBE3's dynamics model has no {', '.join(missing)} (needed by its constraint"
                            f"{'s' * (len(users) > 1)} {', '.join(users)})")
        self.g3 = np.zeros((4, path.n))
        self.view = PathView3(path, self.g3)
        self.kbe = KBE(dynamics, self.view, limits, kp, kv, torque_margin, constraints=second or None,
                       evaluator=evaluator)
        self.given = Given3(dynamics, self.g3)
        self._kbe_evaluate, self._kbe_terms = self.kbe.evaluate, self.kbe.terms  # bound once: run every sample

    def using(self, evaluator: Callable[[KBE], Evaluator]) -> "KBE3":
        """This KBE3 (same model, path, limits, gains, margin and constraints) with the KBE's evaluator
        ``evaluator(kbe)`` (the lean control cycle's, for a run)."""
        return KBE3(*self._args, constraints=self._constraints, evaluator=evaluator, path_kind=self.path_kind)

    def kinds(self) -> tuple[str, ...]:
        """The kinds of the KBE's constraints, then those on top, in order."""
        return self.kbe.kinds() + tuple(c.kind for c in self.constraints)

    def terms(self) -> CTTerms:
        """The KBE's computed-torque terms (9)-(11) of the last :meth:`evaluate` (for the controller to reuse)."""
        return self._kbe_terms()

    @property
    def qddot_d(self) -> np.ndarray:
        """``qddot_d = Gamma' xddot + Gamma'' xdot^2`` (4) of the last :meth:`evaluate` that had constraints on
        top to evaluate: shape ``(n,)``, joint units/s^2."""
        return self.given.qddot_d

    def evaluate(self, x: float, xdot: float, xddot: float, q: np.ndarray, qdot: np.ndarray) -> Bounds3:
        """The :class:`~atls.core.filter3.Bounds3` at the path position ``x`` [path units], velocity ``xdot``
        [path units/s] and acceleration ``xddot`` [path units/s^2], with the measured joint positions ``q``
        and velocities ``qdot`` (shape ``(n,)``) in the feedback terms of (11): the KBE's
        ``(U^-, U^+, xdot^+)`` and each constraint's bounds, intersected; ``v_min`` is 0."""
        b = self._kbe_evaluate(x, xdot, q, qdot)
        u_min, u_max, v_max, j_min, j_max = b.u_min, b.u_max, b.v_max, -_INF, _INF
        if self.constraints:
            given = self.given
            given.start(x, xdot, xddot, q, qdot, self._kbe_terms())
            for c in self.constraints:
                lo, hi, v, jlo, jhi = c.bounds3(given)
                u_min, u_max, v_max = lower_bound(u_min, lo), upper_bound(u_max, hi), upper_bound(v_max, v)
                j_min, j_max = lower_bound(j_min, jlo), upper_bound(j_max, jhi)
        return Bounds3(u_min, u_max, 0.0, v_max, j_min, j_max)
