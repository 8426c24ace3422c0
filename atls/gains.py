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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["LoopCheck", "sampled_loop", "check_gains", "MIN_DAMPING"]

MIN_DAMPING = 0.1
"""A mode with a damping ratio below this (of its equivalent continuous pole) is badly damped."""


@dataclass(frozen=True)
class LoopCheck:
    """The worst mode along the path: its spectral radius, damping ratio, joint and path point."""

    radius: float
    damping: float
    joint: int
    x: float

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


def check_gains(dynamics, path, kp, kv, T: float, points: int = 101) -> LoopCheck:
    """The worst mode of the sampled loop at ``points`` points of the path (see the module text)."""
    kp, kv = np.asarray(kp, dtype=float), np.asarray(kv, dtype=float)
    n = path.n
    g = np.zeros((3, n))
    worst: LoopCheck | None = None
    for x in np.linspace(path.x_start, path.x_end, points):
        path.evaluate(float(x), g)
        M = np.linalg.inv(dynamics.mass_matrix(g[0]))
        values, vectors = np.linalg.eig(sampled_loop(M, kp, kv, T))
        for lam, vec in zip(values, vectors.T):
            joint = int(np.argmax(np.abs(vec[:n]) + np.abs(vec[n:])))
            c = LoopCheck(float(abs(lam)), _damping(complex(lam), T), joint, float(x))
            if worst is None or _badness(c) > _badness(worst):
                worst = c
    assert worst is not None
    return worst
