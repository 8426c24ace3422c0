"""The CI subset of ``benchmarks/filter3_oracle.py``: rest-to-rest moves of the third-order filter against
the exact discrete minimum N* (a linear program over the jerk samples, HiGHS) and, for symmetric jerk,
against Ruckig's continuous optimum.

The benchmark's draw (distances and bounds over several decades, T = 1e-3), kept to moves of at most 500
samples so that the linear programs stay small (100 moves): each move must settle in N* to N* + 2 samples, never
leave a bound at a sample, and give the same bits on both cores.  The full run is 1000 moves of up to
3000 samples (``python benchmarks/filter3_oracle.py``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def oracle():
    sys.path.insert(0, str(BENCHMARKS))
    try:
        import filter3_oracle

        yield filter3_oracle
    finally:
        sys.path.remove(str(BENCHMARKS))
        sys.modules.pop("filter3_oracle", None)


def test_short_moves_settle_within_two_samples_of_the_discrete_minimum(oracle):
    res = oracle.run(moves=100, seed=11, max_samples=500)
    hist = {int(k): v for k, v in res["histogram"].items()}
    assert sum(hist.values()) + len(res["reported"]) == 100
    assert not res["failures"], res["failures"]
    assert min(hist) >= 0 and max(hist) <= oracle.MAX_LATE, hist
    assert res["worst_bound_excess"] <= oracle.BOUND_RTOL
    assert res["ruckig_checked"] > 0 and res["ruckig_min_ratio"] >= 1.0 - 1e-9


def test_the_linear_program_is_the_discrete_minimum(oracle, monkeypatch):
    """The LP's reach against cases worked by hand (T = 1, jerk bound 1, the other bounds slack): in 3
    samples the end conditions leave the jerks ``(j, -2 j, j)``, which reach ``j (19 - 14 + 1)/6 = j``, so
    ``|2 j| <= 1`` gives 1/2; in 4 samples 2 (the LP); in 2 samples nothing."""
    from atls.core.filter3 import Bounds3

    b = Bounds3(u_min=-10.0, u_max=10.0, v_min=-100.0, v_max=100.0, j_min=-1.0, j_max=1.0)
    monkeypatch.setattr(oracle, "T", 1.0)
    assert oracle.max_reach(3, 1.0, b) == pytest.approx(0.5, rel=1e-9)
    assert oracle.max_reach(4, 1.0, b) == pytest.approx(2.0, rel=1e-9)
    assert oracle.max_reach(4, -2.0, b) == pytest.approx(1.0, rel=1e-9)  # in units of |r|
    n_star, below, at, _ = oracle.exact_min_samples(1.9, b, 6)
    assert n_star == 4 and below < 1.0 <= at
