"""Misbehaving scalers for ``benchmarks/adversary.py``: each breaks the scaler protocol one way.

They are referenced as ``adv_scalers:<Name>`` with this folder on ``PYTHONPATH`` (the harness
puts it there for the ``atls`` command and its spawned workers).  Every one plays the nominal
time-law (as the ``none`` scaler does) except where it misbehaves, so that a run that survives
the misbehaviour is an ordinary run.
"""

from __future__ import annotations

import os
import threading
import time

from atls.scalers import PathSample

SAMPLE_BOOM = "adversary-sample-boom"
RESET_BOOM = "adversary-reset-boom"
INIT_BOOM = "adversary-init-boom"
EXIT_STATUS = 5
"""The status of ``SystemExit`` raised in ``sample``."""
OS_EXIT_STATUS = 57
"""The status ``os._exit`` ends the process with (cannot be contained in-process)."""
FAIL_AT = 10
"""The control sample at which the failing scalers fail (after a few good ones)."""


class Nominal:
    """``x = r(t)``: the base of the misbehaving scalers."""

    name = "adversary"

    def __init__(self, context, options) -> None:
        self.timelaw = context.timelaw

    def reset(self) -> None:
        pass

    def good(self, t: float) -> PathSample:
        r, rdot, rddot = self.timelaw.evaluate(t)
        return PathSample(r, rdot, rddot, r, rdot)

    def sample(self, k, t, q, qdot):
        return self.good(t)


class RaiseInSample(Nominal):
    def sample(self, k, t, q, qdot):
        if k >= FAIL_AT:
            raise RuntimeError(SAMPLE_BOOM)
        return self.good(t)


class WrongType(Nominal):
    def sample(self, k, t, q, qdot):
        return "not a PathSample" if k >= FAIL_AT else self.good(t)


class WrongLength(Nominal):
    def sample(self, k, t, q, qdot):
        return (1.0, 2.0) if k >= FAIL_AT else self.good(t)


class NaNSample(Nominal):
    def sample(self, k, t, q, qdot):
        if k >= FAIL_AT:
            nan = float("nan")
            return PathSample(nan, nan, nan, nan, nan)
        return self.good(t)


class ResetRaises(Nominal):
    def reset(self) -> None:
        raise RuntimeError(RESET_BOOM)


class InitRaises(Nominal):
    def __init__(self, context, options) -> None:
        raise RuntimeError(INIT_BOOM)


class SysExitInSample(Nominal):
    def sample(self, k, t, q, qdot):
        if k >= FAIL_AT:
            raise SystemExit(EXIT_STATUS)
        return self.good(t)


class OsExitInSample(Nominal):
    def sample(self, k, t, q, qdot):
        if k >= FAIL_AT:
            os._exit(OS_EXIT_STATUS)
        return self.good(t)


class Slow(Nominal):
    """50 ms per sample: 50 times a 1 ms control cycle."""

    def sample(self, k, t, q, qdot):
        time.sleep(0.05)
        return self.good(t)


class Unpicklable(Nominal):
    """Holds a lock and a lambda: the object cannot be pickled (a sweep must send names, not it)."""

    def __init__(self, context, options) -> None:
        super().__init__(context, options)
        self.lock = threading.Lock()
        self.hook = lambda t: t


unpicklable_factory = lambda context, options: Unpicklable(context, options)  # noqa: E731 (a lambda on purpose)


class FinishMarker(Nominal):
    """Plays the nominal time-law and appends the wall-clock time to the file ``$ADV_FINISH_LOG``
    at the control sample of ``t = $ADV_END`` (the run's last): when each run of a sweep finished."""

    def __init__(self, context, options) -> None:
        super().__init__(context, options)
        self.log = os.environ.get("ADV_FINISH_LOG")
        self.end = float(os.environ.get("ADV_END", "inf"))

    def sample(self, k, t, q, qdot):
        if self.log and t >= self.end - 1e-9:
            with open(self.log, "a") as f:
                f.write(f"{time.time()!r}\n")
        return self.good(t)
