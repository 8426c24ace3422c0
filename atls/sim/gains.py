"""Is the sampled computed-torque loop stable?  Eq. (8) with its gains, at the controller's rate.

With the model exact, the computed torque (8) leaves the tracking error
``e = q_d - q`` to ``H(q) e'' = -Kp e - Kv e'``; sampled at ``T`` and held in
between (the 1 kHz sample-and-hold), the error's state ``z = (e, e')`` moves as

    z_{k+1} = (A - B H^-1 [Kp  Kv]) z_k,   A = [[I, T I], [0, I]],   B = [[T^2/2 I], [T I]],

whose eigenvalues decide the loop: outside the unit circle it is unstable (the
error grows whatever the scaler does), near the negative real axis badly damped
(it rings at the sampling frequency).  Light links make ``H^-1 Kv T`` large: a
gain that suits a heavy shoulder can make a light wrist unstable at 1 kHz.
:func:`check_gains` evaluates the loop along the path (``H`` at ``Gamma(x)``)
and names the joint that moves most in the worst mode.

For one joint (``m = H^-1``, ``a = m kp T^2``, ``b = m kv T``) the loop is
stable exactly when ``a / 2 < b < 2``: ``kv`` too low for ``kp`` (``kv < kp T / 2``)
leaves too little damping and a slow oscillation grows (raise ``kv`` or lower
``kp``); ``kv`` too high for the inertia (``kv > 2 H / T``) puts a pole beyond -1,
a ringing at the sampling frequency (lower ``kv``); ``kp`` too high (``kp > 4 H / T^2``)
leaves no ``kv`` that works (lower ``kp``); ``kp`` too low is never unstable,
only slow.  With coupled joints the same directions hold near the worst mode,
and :func:`advise` finds them on the loop's own eigenvalues: it nudges the worst
joint's ``kp`` and ``kv`` up and down and keeps the changes that move the worst
pole inwards (or raise its damping).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["LoopCheck", "Advice", "sampled_loop", "check_gains", "advise", "MIN_DAMPING"]

MIN_DAMPING = 0.1
"""A mode with a damping ratio below this (of its equivalent continuous pole) is badly damped."""


@dataclass(frozen=True)
class LoopCheck:
    """The worst mode along the path: its spectral radius, damping ratio, joint and path point."""

    radius: float
    damping: float
    joint: int
    x: float
    pole: complex = 0j
    """The worst mode's eigenvalue (of the sampled loop at ``x``)."""

    @property
    def unstable(self) -> bool:
        return self.radius >= 1.0

    @property
    def badly_damped(self) -> bool:
        return not self.unstable and self.damping < MIN_DAMPING


def sampled_loop(M: np.ndarray, kp: np.ndarray, kv: np.ndarray, T: float) -> np.ndarray:
    """The error's transition matrix over one sample, ``A - B M [Kp Kv]`` with ``M = H^-1`` (2n x 2n)."""
    n = len(kp)
    eye = np.eye(n)
    A = np.block([[eye, T * eye], [np.zeros((n, n)), eye]])
    B = np.vstack([0.5 * T * T * eye, T * eye])
    K = np.hstack([M * kp[None, :], M * kv[None, :]])  # M @ diag(kp), M @ diag(kv)
    return A - B @ K


def _damping(z: complex, T: float) -> float:
    """The damping ratio of the continuous pole ``s = log(z) / T``."""
    if z == 0:
        return 1.0
    s = complex(math.log(abs(z)), math.atan2(z.imag, z.real)) / T
    return -s.real / abs(s) if abs(s) > 0 else 1.0


def _badness(c: LoopCheck) -> tuple[int, float]:
    return (1, c.radius) if c.unstable else (0, -c.damping)


def _overflowing_joint(M: np.ndarray, kp: np.ndarray, kv: np.ndarray) -> int:
    """The first joint whose gains, times ``M = H^-1``, are not finite numbers (0 where none is)."""
    with np.errstate(all="ignore"):
        bad = ~np.all(np.isfinite(M * kp[None, :]) & np.isfinite(M * kv[None, :]), axis=0)
    return int(np.argmax(bad))


def _modes(M: np.ndarray, kp: np.ndarray, kv: np.ndarray, T: float, x: float) -> list[LoopCheck]:
    """Every mode of the sampled loop with ``M = H^-1`` (at path point ``x``), with the joint that
    moves most in it.  Gains so large that the loop's matrix overflows make one mode of infinite
    radius (unstable beyond doubt: the error grows by more than any float per sample) on the first
    joint that overflows, rather than an eigenvalue problem no solver takes."""
    n = len(kp)
    with np.errstate(all="ignore"):
        loop = sampled_loop(M, kp, kv, T)
    values = vectors = None
    if np.all(np.isfinite(loop)):
        try:
            values, vectors = np.linalg.eig(loop)
        except np.linalg.LinAlgError:  # no convergence: entries too far apart in magnitude
            pass
    if values is None or not (np.all(np.isfinite(values)) and np.all(np.isfinite(vectors))):
        return [LoopCheck(math.inf, 0.0, _overflowing_joint(M, kp, kv), x, complex(math.inf, 0.0))]
    return [LoopCheck(float(abs(lam)), _damping(complex(lam), T), int(np.argmax(np.abs(vec[:n]) + np.abs(vec[n:]))),
                      x, complex(lam)) for lam, vec in zip(values, vectors.T)]


def _worst_mode(M: np.ndarray, kp: np.ndarray, kv: np.ndarray, T: float, x: float,
                joint: int | None = None) -> LoopCheck:
    """The worst mode of the sampled loop with ``M = H^-1`` (at path point ``x``); with ``joint``,
    the worst of the modes that move that joint most (a good one where none does)."""
    modes = [c for c in _modes(M, kp, kv, T, x) if joint is None or c.joint == joint]
    if not modes:
        return LoopCheck(0.0, 1.0, -1 if joint is None else joint, x, 0j)
    return max(modes, key=_badness)


def _inverse_inertia(dynamics, path, x: float) -> np.ndarray:
    g = np.zeros((3, path.n))
    path.evaluate(float(x), g)
    return np.linalg.inv(dynamics.mass_matrix(g[0]))


def check_gains(dynamics, path, kp, kv, T: float, points: int = 101) -> LoopCheck:
    """The worst mode of the sampled loop at ``points`` points of the path (see the module text)."""
    kp, kv = np.asarray(kp, dtype=float), np.asarray(kv, dtype=float)
    worst: LoopCheck | None = None
    for x in np.linspace(path.x_start, path.x_end, points):
        c = _worst_mode(_inverse_inertia(dynamics, path, float(x)), kp, kv, T, float(x))
        if worst is None or _badness(c) > _badness(worst):
            worst = c
    assert worst is not None
    return worst


@dataclass(frozen=True)
class Advice:
    """What to change in the worst joint's gains, as found on the loop's eigenvalues by
    :func:`advise`: ``kv`` and ``kp`` are ``"raise"``, ``"lower"`` or ``None`` (neither way helps);
    ``kv_fixes`` / ``kp_fixes`` whether that change alone (far enough) makes the loop stable and
    well damped there."""

    joint: int
    kv: str | None
    kp: str | None
    kv_fixes: bool = False
    kp_fixes: bool = False

    def text(self) -> str:
        """The advice in words, for a warning that names the joint (``its`` is that joint)."""
        fixes = [f"{way} its controller.{k}" for k, way, ok in (("kv", self.kv, self.kv_fixes),
                                                                 ("kp", self.kp, self.kp_fixes)) if way and ok]
        helps = [f"{way}ing its controller.{k}".replace("eing", "ing")
                 for k, way, ok in (("kv", self.kv, self.kv_fixes), ("kp", self.kp, self.kp_fixes)) if way and not ok]
        if not fixes and not helps:
            return "no change of that joint's kp or kv alone helps: change the other joints' gains"
        if not fixes:
            return " and ".join(helps) + (" help, neither alone is enough" if len(helps) > 1 else
                                          " helps, but is not enough alone")
        text = fixes[0] + "".join(f" (or {f})" for f in fixes[1:]) + "".join(f" ({h} helps too)" for h in helps)
        return f"{self._why()}: {text}"

    def _why(self) -> str:
        if self.kv_fixes and self.kv == "raise":
            return "too little damping, kv is too low for kp there"
        if self.kv_fixes and self.kv == "lower":
            return "its inertia is too small for this kv at this rate (the loop rings at the sampling frequency)"
        return "kp is too high for its inertia at this rate (no kv alone makes the loop stable and well damped)"


def _scaled(kp: np.ndarray, kv: np.ndarray, which: str, joint: int, f: float) -> tuple[np.ndarray, np.ndarray]:
    kp, kv = kp.copy(), kv.copy()
    (kv if which == "kv" else kp)[joint] *= f
    return kp, kv


_REACH = 1e15
"""How far :func:`advise` goes in one way (a factor) looking for a good loop: a gain off by twelve
orders of magnitude (``kv = 1e-12``) is still told what fixes it."""


@dataclass(frozen=True)
class _Way:
    """A way to change one gain of one joint: ``"raise"`` / ``"lower"`` (``None``: neither helps),
    whether it makes the loop good, and the factor that does (or that helps most)."""

    way: str | None
    fixes: bool
    factor: float


def _direction(M, kp, kv, T, x, which: str, joint: int, step: float) -> _Way:
    """The way to change ``which`` (``kp`` or ``kv``) of ``joint``, judged on the modes that move
    that joint most at ``x``.

    Each way is followed by factors of ``step`` up to :data:`_REACH`.  A factor fixes the joint when
    its modes become good (stable, well damped) and the loop as a whole is no worse than the other
    joints' modes were (a bad mode that only moves to another joint is no fix).  A way that fixes
    wins (the one that needs the smaller factor), else the way whose best beats the present most."""
    now = _badness(_worst_mode(M, kp, kv, T, x, joint))
    others = [c for c in _modes(M, kp, kv, T, x) if c.joint != joint]
    rest = max([(0, -MIN_DAMPING), *map(_badness, others)])
    fixing: dict[str, float] = {}
    helping: dict[str, tuple[tuple, float]] = {}
    for way, f in (("raise", step), ("lower", 1.0 / step)):
        best = (now, 1.0)
        for k in range(1, int(math.log(_REACH) / math.log(step)) + 1):
            gains = _scaled(kp, kv, which, joint, f ** k)
            c = _worst_mode(M, *gains, T, x, joint)
            if not (c.unstable or c.badly_damped) and _badness(_worst_mode(M, *gains, T, x)) <= rest:
                fixing[way] = f ** k
                break
            best = min(best, (_badness(c), f ** k))
        if best[0] < now:
            helping[way] = best
    if fixing:
        way = min(fixing, key=lambda w: abs(math.log(fixing[w])))
        return _Way(way, True, fixing[way])
    if helping:
        way = min(helping, key=lambda w: helping[w][0])
        return _Way(way, False, helping[way][1])
    return _Way(None, False, 1.0)


def advise(dynamics, path, kp, kv, T: float, loop: LoopCheck, step: float = 1.2) -> list[Advice]:
    """What to change, joint by joint, at the worst point ``loop.x`` of ``loop`` (from
    :func:`check_gains`): one :class:`Advice` for ``loop``'s joint, then, with the change that fixes
    its modes made, for the joint of the worst mode still bad, and so on (each joint once).  Each of
    a joint's ``kp`` and ``kv`` is followed up and down by factors of ``step``, judged on the modes
    that move that joint most: the way that makes them good (or, failing that, better: a smaller
    spectral radius when unstable, more damping when badly damped) is the advice."""
    with np.errstate(over="ignore", invalid="ignore"):  # huge gains overflow: an infinite mode (_modes)
        return _advise(dynamics, path, np.array(kp, dtype=float), np.array(kv, dtype=float), T, loop, step)


def _advise(dynamics, path, kp: np.ndarray, kv: np.ndarray, T: float, loop: LoopCheck,
            step: float) -> list[Advice]:
    M = _inverse_inertia(dynamics, path, loop.x)
    out: list[Advice] = []
    c = _worst_mode(M, kp, kv, T, loop.x)
    while (c.unstable or c.badly_damped) and c.joint not in [a.joint for a in out]:
        j = c.joint
        v, p = (_direction(M, kp, kv, T, loop.x, which, j, step) for which in ("kv", "kp"))
        out.append(Advice(j, v.way, p.way, v.fixes, p.fixes))
        # go on from the gains that fix this joint (or help it most), kv first
        change = next((w for w in (v, p) if w.fixes), None) or (v if v.way else p)
        if change.way is None:
            break
        (kv if change is v else kp)[j] *= change.factor
        c = _worst_mode(M, kp, kv, T, loop.x)
    return out
