"""The C core of the filter (atls/core/_cfilter.c) against the pure-Python reference: identical bits,
the same exceptions, in ordinary and in extreme ranges, with both state arithmetics."""

from __future__ import annotations

import math
import random
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from atls import ATLSFilter, Bounds
from atls.core import filter as filt

REPO_ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(filt.IMPLEMENTATION != "C", reason="the C core is not built here")

_num = st.one_of(
    st.floats(-1e3, 1e3), st.floats(-1e-3, 1e-3),
    st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf, 1e-101, -1e-101, 1e120, -1e120, 5e-324]),
)


def _pair(T, x0, xd0, compensated=False):
    return (ATLSFilter(T, x0, xd0, compensated=compensated),
            ATLSFilter(T, x0, xd0, compensated=compensated, pure_python=True))


def _same(a, b) -> bool:
    return all((u == v and math.copysign(1, u) == math.copysign(1, v)) or (u != u and v != v)
               for u, v in zip(a, b))


def test_default_is_the_c_core():
    assert ATLSFilter(1e-3).implementation == "C"
    assert ATLSFilter(1e-3, pure_python=True).implementation == "Python"


@settings(max_examples=300, deadline=None)
@given(st.sampled_from([1e-4, 1e-3, 1e-2]), st.floats(-10, 10), st.floats(-5, 5),
       st.lists(st.tuples(_num, _num, _num, _num, _num, _num), min_size=1, max_size=30), st.booleans())
def test_c_and_python_agree_bit_for_bit(T, x0, xd0, steps, compensated):
    c, p = _pair(T, x0, xd0, compensated)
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
    from atls.core._cfilter import control_law as c_law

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


# --- extreme ranges (issue 12): bounds of 1e-9 and 1e9, ratios up to 1e18, infinities, huge values

_EXTREME = [0.0, -0.0, math.nan, math.inf, -math.inf, 1e-300, -1e-300, 1e-101, -1e-101, 1e-9, -1e-9, 1e9, -1e9,
            1e18, -1e18, 1e99, -1e99, 1e306, -1e306, sys.float_info.max, -sys.float_info.max, 5e-324]


def _extreme(rng):
    p = rng.random()
    if p < 0.3:
        return rng.choice(_EXTREME)
    return math.copysign(10.0 ** rng.uniform(-9, 9), rng.random() - 0.5)


def test_extreme_ranges_agree_bit_for_bit():
    rng = random.Random(12)
    for episode in range(300):
        T = rng.choice([filt.T_MIN, 1e-6, 1e-4, 1e-3, 1e-2, 1.0, filt.T_MAX])
        x0 = rng.choice([0.0, 1e15, -1e99, filt.STATE_LIMIT, rng.uniform(-10, 10)])
        c, p = _pair(T, x0, rng.uniform(-10, 10), episode % 2 == 1)
        b = [_extreme(rng) for _ in range(4)]
        for k in range(200):
            if rng.random() < 0.2:
                b[rng.randrange(4)] = _extreme(rng)
            r, rdot = _extreme(rng) if rng.random() < 0.1 else rng.uniform(-20, 20), _extreme(rng)
            bounds = Bounds(*b)
            sc, sp = c.step(r, rdot, bounds), p.step(r, rdot, bounds)
            assert _same(sc[:3], sp[:3]) and sc[3] == sp[3], (episode, k, T, r, rdot, bounds, sc, sp)
            assert all(math.isfinite(v) for v in sc[:3])
        assert _same(c.state, p.state)


@pytest.mark.parametrize("args", [
    ("1.0", 0.0, Bounds(-1, 1, 0, 1)), (1.0, None, Bounds(-1, 1, 0, 1)), (1.0, 0.0, (1.0, 2.0)),
    (1.0, 0.0, (-1.0, 1.0, 0.0, 1.0, 2.0)), (1.0, 0.0, 5), (1.0, 0.0, [-1.0, "x", 0.0, 1.0]),
    (10 ** 400, 0.0, (-1, 1, 0, 1)),
])
def test_same_exceptions(args):
    c, p = _pair(1e-3, 0.3, 0.1)
    with pytest.raises(Exception) as ec:
        c.step(*args)
    with pytest.raises(Exception) as ep:
        p.step(*args)
    assert type(ec.value) is type(ep.value), (ec.value, ep.value)
    assert c.state == p.state == (0.3, 0.1)
    assert c.step(1.0, 0.0, Bounds(-1, 1, 0, 1)) == p.step(1.0, 0.0, Bounds(-1, 1, 0, 1))  # history untouched


def test_compiled_without_contraction():
    """Identical bits need IEEE doubles without fused multiply-add (GCC's default on aarch64)."""
    ext = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["ext-modules"]
    assert "-ffp-contract=off" in ext[0]["extra-compile-args"]
    from atls.core import _cfilter

    assert _cfilter.CORE_VERSION == filt.CORE_VERSION


def test_import_check_rejects_a_core_with_other_bits(monkeypatch):
    """What the import-time check does with a core built with contraction: it refuses it."""
    class Contracted(filt.PyCore):
        def step(self, r, rdot, bounds):
            s = super().step(r, rdot, bounds)
            return s._replace(xddot=math.nextafter(s.xddot, math.inf)) if s.xddot else s

    assert filt._cores_agree(filt._Core)
    assert not filt._cores_agree(Contracted)
    from atls.core import _cfilter

    monkeypatch.setattr(_cfilter, "CONSTANTS", {**_cfilter.CONSTANTS, "ACCEL_LIMIT": 1e9})
    core, name, problem = filt._load_core()
    assert core is filt.PyCore and name == "Python" and "constants" in problem
    monkeypatch.setattr(_cfilter, "CORE_VERSION", filt.CORE_VERSION - 1)
    core, name, problem = filt._load_core()
    assert core is filt.PyCore and name == "Python" and "stale" in problem


def test_cores_take_the_same_constructor_arguments():
    from atls.core._cfilter import Core

    for args in [(1e-3, 0, 0), (np.float64(1e-3), np.int32(1), True)]:
        c, p = Core(*args, filt.Sample), filt.PyCore(*args, filt.Sample)
        assert (c.T, c.x, c.xdot) == (p.T, p.x, p.xdot) and all(type(v) is float for v in (p.T, p.x, p.xdot))
    for bad in [("1e-3", 0.0, 0.0), (1e-3, None, 0.0)]:
        with pytest.raises(TypeError):
            Core(*bad, filt.Sample)
        with pytest.raises(TypeError):
            filt.PyCore(*bad, filt.Sample)
    c, p = Core(1e-3, 0.0, 0.0, filt.Sample, True), filt.PyCore(1e-3, 0.0, 0.0, filt.Sample, True)
    assert c.compensated is p.compensated is True
