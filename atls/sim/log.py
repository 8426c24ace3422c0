"""The run log: one preallocated table, one row per control sample.

Each row holds the path signals (``SCALARS``) and the joint vectors
(``VECTORS``, ``n`` columns each) of one sample; the controller writes a row
per sample (:meth:`Log.row`), the plant the number of velocity-clipped physics
steps after it (``clipped_steps``).  Signals are read by name, cut to the
``length`` rows written: ``log.x``, ``log.tau`` (an ``(length, n)`` array),
``log.infeasible`` (bool), ``log.vel_clipped``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["Log", "SCALARS", "VECTORS"]

SCALARS = ("t", "r", "rdot", "x", "xdot", "xddot", "u_min", "u_max", "v_min", "v_max", "infeasible")
"""Path signals per sample: time [s], the nominal r, rdot, the path motion x, xdot, xddot,
the bounds U^-, U^+, xdot^-, xdot^+ the scaler worked under (NaN: none), and 1.0 where the
acceleration range was empty (U^+ < U^-)."""

VECTORS = ("q", "qdot", "q_meas", "qdot_meas", "q_d", "qdot_d", "qddot_d", "tau_cmd", "tau")
"""Joint vectors per sample: true and measured state, the reference (1), (3), (4), the
unsaturated torque command (8) and the torque applied after the saturation (6)."""


class Log:
    """Signals of one run, preallocated for ``n_samples`` control samples of ``n`` joints.

    ``table`` is ``(n_samples, len(SCALARS) + n len(VECTORS))``, NaN where unwritten;
    :meth:`column` gives a signal's column (an int) or columns (a slice).
    ``clipped_steps[k]`` counts the physics steps after sample k whose joint velocity was
    saturated (7).  ``T`` is the control period, ``h`` the physics step.
    """

    def __init__(self, n_samples: int, n: int, T: float, h: float) -> None:
        self.n_samples = n_samples
        self.n = n
        self.T = T
        self.h = h
        self._columns: dict[str, int | slice] = {name: i for i, name in enumerate(SCALARS)}
        start = len(SCALARS)
        for name in VECTORS:
            self._columns[name] = slice(start, start + n)
            start += n
        self.table = np.full((n_samples, start), np.nan)
        self.clipped_steps = np.zeros(n_samples, dtype=np.int32)
        self.length = 0

    def column(self, name: str) -> int | slice:
        return self._columns[name]

    def row(self, k: int) -> np.ndarray:
        """Row k of the table (a view, for the writer)."""
        return self.table[k]

    @property
    def vel_clipped(self) -> np.ndarray:
        return self.clipped_steps[: self.length]

    @property
    def infeasible(self) -> np.ndarray:
        return self.table[: self.length, self._columns["infeasible"]] > 0.0

    def signals(self) -> np.ndarray:
        """The rows written (a view)."""
        return self.table[: self.length]

    def frame(self, joint_names=None):
        """The rows written as a pandas DataFrame: the path signals, then one column per joint and
        vector (``q[<joint>]``, ...; joints numbered when ``joint_names`` is not given)."""
        import pandas as pd  # deferred: pandas is heavy to import and only some calls need it

        names = list(joint_names) if joint_names is not None else [str(j) for j in range(self.n)]
        cols = list(SCALARS) + [f"{v}[{j}]" for v in VECTORS for j in names]
        df = pd.DataFrame(self.signals(), columns=cols)
        df["infeasible"] = df["infeasible"] > 0.0
        df["vel_clipped"] = self.vel_clipped
        return df

    def __getattr__(self, name: str) -> np.ndarray:
        # reached only for names that are not attributes: the signals
        columns = self.__dict__.get("_columns")
        if columns is None or name not in columns:
            raise AttributeError(name)
        return self.table[: self.length, columns[name]]
