"""Measurement of the joint state: the true q, qdot plus seeded sensor noise.

Noise is drawn once per run, before it starts (the control loop makes no draws),
from ``numpy.random.default_rng(seed)``; its amplitude is given peak to peak:
``uniform`` draws from ``[-pp/2, pp/2]``; ``gaussian`` has standard deviation
``pp/6`` (99.7 % of the draws within the peak-to-peak band).

A measurement that is NaN or inf (a sensor dropout, emulated by ``nan_rate``)
is replaced by the last finite measurement (sample and hold; the initial state
given to ``start`` before any), and counted in ``dropouts``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["NoiseSpec", "Sensor", "silent"]


@dataclass(frozen=True)
class NoiseSpec:
    kind: str = "uniform"
    q_pp: float = 0.0
    qdot_pp: float = 0.0
    seed: int = 0
    nan_rate: float = 0.0

    def describe(self) -> str:
        """One line for a reader: ``uniform, q 0.02 and qdot 0.08 peak to peak, seed 1``."""
        text = f"{self.kind}, q {self.q_pp:g} and qdot {self.qdot_pp:g} peak to peak, seed {self.seed}"
        return text + (f", {self.nan_rate:g} of the samples NaN" if self.nan_rate else "")

    def as_dict(self) -> dict:
        return {"kind": self.kind, "q_pp": self.q_pp, "qdot_pp": self.qdot_pp, "seed": self.seed,
                "nan_rate": self.nan_rate}


def silent(noise: NoiseSpec | None) -> bool:
    """Whether ``noise`` adds nothing to a measurement (none, or zero amplitudes and no dropouts)."""
    return noise is None or (noise.q_pp == 0 and noise.qdot_pp == 0 and noise.nan_rate == 0)


def _draw(rng: np.random.Generator, kind: str, pp: float, shape: tuple[int, int]) -> np.ndarray:
    if pp == 0.0:
        return np.zeros(shape)
    if kind == "uniform":
        return rng.uniform(-0.5 * pp, 0.5 * pp, size=shape)
    if kind == "gaussian":
        return rng.normal(0.0, pp / 6.0, size=shape)
    raise ValueError(f"unknown noise kind {kind!r} (uniform or gaussian)")


class Sensor:
    """``measure(k, qpos, qvel)`` returns this sample's measured ``(q, qdot)`` (reused buffers)."""

    def __init__(self, n: int, n_samples: int, noise: NoiseSpec | None) -> None:
        self.n = n
        self.q = np.zeros(n)
        self.qdot = np.zeros(n)
        self._last_q = np.zeros(n)
        self._last_qdot = np.zeros(n)
        self.dropouts = 0
        self.noise = noise
        if noise is None:
            self._nq = self._nqd = None
            self._nan = None
            return
        rng = np.random.default_rng(noise.seed)
        shape = (n_samples, n)
        self._nq = _draw(rng, noise.kind, noise.q_pp, shape)
        self._nqd = _draw(rng, noise.kind, noise.qdot_pp, shape)
        self._nan = rng.random(n_samples) < noise.nan_rate if noise.nan_rate > 0 else None

    @property
    def draws(self) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
        """The run's noise, drawn before it starts: the q and the qdot noise of every sample
        (``(n_samples, n)`` each, ``None`` without noise) and the dropout mask (``None`` without
        dropouts); what a compiled measurement (:mod:`atls.sim.cycle`) reads instead of :meth:`measure`."""
        return self._nq, self._nqd, self._nan

    @property
    def fallback(self) -> tuple[np.ndarray, np.ndarray]:
        """What a dropout is replaced by now: the last finite measurement (the state given to
        :meth:`start` before any)."""
        return self._last_q, self._last_qdot

    def start(self, q0: np.ndarray, qdot0: np.ndarray) -> None:
        """The fallback for a dropout on the very first sample: the plant's initial state."""
        np.copyto(self._last_q, q0)
        np.copyto(self._last_qdot, qdot0)

    def measure(self, k: int, qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q, qdot = self.q, self.qdot
        if self._nq is None:
            np.copyto(q, qpos)
            np.copyto(qdot, qvel)
        else:
            np.add(qpos, self._nq[k], out=q)
            np.add(qvel, self._nqd[k], out=qdot)
            if self._nan is not None and self._nan[k]:
                q.fill(math.nan)
        if not math.isfinite(q.dot(q) + qdot.dot(qdot)):
            self.dropouts += 1
            np.copyto(q, self._last_q)
            np.copyto(qdot, self._last_qdot)
            return q, qdot
        # the buffers swap roles: this sample's measurement is the next one's fallback
        self.q, self._last_q = self._last_q, q
        self.qdot, self._last_qdot = self._last_qdot, qdot
        return q, qdot
