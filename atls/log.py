"""The run log: preallocated arrays, one row per control sample."""

from __future__ import annotations

import numpy as np

__all__ = ["Log", "SCALAR_COLUMNS", "VECTOR_FIELDS"]

SCALAR_COLUMNS = ("t", "r", "rdot", "x", "xdot", "xddot", "u_min", "u_max", "v_min", "v_max")
VECTOR_FIELDS = ("q", "qdot", "q_meas", "qdot_meas", "q_d", "qdot_d", "qddot_d", "tau_cmd", "tau")


class Log:
    """Signals of one run, preallocated for ``n_samples`` control samples.

    Scalars live in one ``(n_samples, 10)`` array ``scalars`` (columns
    ``SCALAR_COLUMNS``), joint vectors in ``(n_samples, n)`` arrays in
    ``vectors``; both are read as attributes (``log.x``, ``log.tau``), cut to
    the ``length`` rows written.  ``vel_clipped[k]`` counts the physics steps
    after sample k whose joint velocity was saturated; ``infeasible[k]`` marks
    samples with an empty acceleration range.
    """

    def __init__(self, n_samples: int, n: int, T: float, h: float) -> None:
        self.n_samples = n_samples
        self.n = n
        self.T = T
        self.h = h
        self.scalars = np.full((n_samples, len(SCALAR_COLUMNS)), np.nan)
        self.vectors = {name: np.full((n_samples, n), np.nan) for name in VECTOR_FIELDS}
        self._vel_clipped = np.zeros(n_samples, dtype=np.int32)
        self._infeasible = np.zeros(n_samples, dtype=bool)
        self.length = 0

    @property
    def vel_clipped(self) -> np.ndarray:
        return self._vel_clipped[: self.length]

    @property
    def infeasible(self) -> np.ndarray:
        return self._infeasible[: self.length]

    def __getattr__(self, name: str) -> np.ndarray:
        # reached only for names that are not attributes: the signals
        if name in SCALAR_COLUMNS:
            return self.scalars[: self.length, SCALAR_COLUMNS.index(name)]
        vectors = self.__dict__.get("vectors")
        if vectors is not None and name in vectors:
            return vectors[name][: self.length]
        raise AttributeError(name)
