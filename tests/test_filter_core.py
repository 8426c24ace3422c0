"""The C core of the filter (atls/_cfilter.c) against the pure-Python reference: identical bits."""

from __future__ import annotations

import math
import random

import pytest
from hypothesis import given, settings, strategies as st

from atls import ATLSFilter, Bounds
from atls import filter as filt

pytestmark = pytest.mark.skipif(filt.IMPLEMENTATION != "C", reason="the C core is not built here")

_num = st.one_of(
    st.floats(-1e3, 1e3), st.floats(-1e-3, 1e-3),
    st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf, 1e-101, -1e-101, 1e120, -1e120, 5e-324]),
)


def _pair(T, x0, xd0):
    return ATLSFilter(T, x0, xd0), ATLSFilter(T, x0, xd0, pure_python=True)


def _same(a, b) -> bool:
    return all((u == v and math.copysign(1, u) == math.copysign(1, v)) or (u != u and v != v)
               for u, v in zip(a, b))


def test_default_is_the_c_core():
    assert ATLSFilter(1e-3).implementation == "C"
    assert ATLSFilter(1e-3, pure_python=True).implementation == "Python"


@settings(max_examples=300, deadline=None)
@given(st.sampled_from([1e-4, 1e-3, 1e-2]), st.floats(-10, 10), st.floats(-5, 5),
       st.lists(st.tuples(_num, _num, _num, _num, _num, _num), min_size=1, max_size=30))
def test_c_and_python_agree_bit_for_bit(T, x0, xd0, steps):
    c, p = _pair(T, x0, xd0)
    for r, rdot, a, b, vmin, vmax in steps:
        bounds = Bounds(a, b, vmin, vmax)
        sc, sp = c.step(r, rdot, bounds), p.step(r, rdot, bounds)
        assert _same(sc[:3], sp[:3]) and sc[3] == sp[3], (r, rdot, bounds, sc, sp)
        assert _same(c.state, p.state)


def test_long_random_runs_agree():
    rng = random.Random(7)
    for _ in range(20):
        c, p = _pair(1e-3, rng.uniform(-1, 1), rng.uniform(-1, 1))
        for k in range(2000):
            b = Bounds(-rng.uniform(0.1, 5), rng.uniform(0.1, 5), rng.choice([0.0, -rng.uniform(0, 2)]),
                       rng.choice([math.inf, rng.uniform(0.1, 2)]))
            r, rdot = math.sin(k * 1e-3) * 3, math.cos(k * 1e-3) * 3
            assert c.step(r, rdot, b) == p.step(r, rdot, b)
        assert c.state == p.state


def test_control_law_agrees():
    from atls._cfilter import control_law as c_law

    rng = random.Random(3)
    for _ in range(20000):
        args = (rng.uniform(-1, 1), rng.uniform(-2, 2), rng.uniform(0, 1), -rng.uniform(0.1, 9),
                rng.uniform(0.1, 9), rng.choice([0.0, -math.inf]), rng.choice([math.inf, rng.uniform(1, 3)]), 1e-3)
        assert c_law(*args) == filt.control_law(*args)


def test_c_core_argument_errors():
    f = ATLSFilter(1e-3)
    with pytest.raises(TypeError):
        f.step(1.0, 0.0)
    with pytest.raises(TypeError):
        f.step(1.0, 0.0, (1.0, 2.0))
    with pytest.raises(TypeError):
        f.step("a", 0.0, Bounds(-1, 1, 0, 1))
    s = f.step(1.0, 0.0, [-1.0, 1.0, 0.0, 1.0])  # any 4-sequence works
    assert s.xddot == 1.0
