"""The peers (symmetric, dahl_nielsen, ruckig, toppra) behind the scaler interface.

Checked here without the plant where possible (an ideal plant: the measured
state is the path state, ``q = Gamma(x)``, ``qdot = Gamma' xdot``), and in closed
loop on the 2R arm with gravity for the n-joint case.
"""

from __future__ import annotations

from pathlib import Path

import dataclasses
import math

import numpy as np
import pytest

from atls import scalers
from atls.experiment.config import load_experiment
from atls.experiment.spec import KindSpec, RunSpec
from atls.core.filter import Bounds, control_law
from atls.sim.robots import InverseDynamics
from atls.experiment.prepare import prepare
from atls.experiment.run import run
from atls.core.timelaws import TimeLawInverse
from atls.scalers.symmetric import SymmetricFilter, symmetric_law
from atls.core.lookahead import path_dynamics
from atls.scalers.toppra import _torque_residual, time_optimal_profile
from atls.core.timelaws import PiecewisePolynomial, Trapezoidal, paper_timelaw

REPO_ROOT = Path(__file__).resolve().parents[1]

PEERS = ("symmetric", "dahl_nielsen", "ruckig", "toppra")
ONLINE = ("symmetric", "dahl_nielsen", "ruckig")  # the KBE-driven online peers
EXPERIMENTS = REPO_ROOT / "experiments"


@pytest.fixture(scope="module")
def paper():
    e = load_experiment(EXPERIMENTS / "paper_cartesian.toml")
    s = prepare(e)
    return e, s


@pytest.fixture(scope="module")
def arm():
    e = load_experiment(EXPERIMENTS / "planar_2r_too_fast.toml")
    return e, prepare(e)


def _context(s, **dyn):
    return s.context(InverseDynamics(s.robot, **dyn))


def _state(sc):
    f = getattr(sc, "filter", None)
    return (f.x, f.xdot) if f is not None else (sc.x, sc.xdot)


def ideal_loop(sc, path, T: float, n: int):
    """Run a scaler for n samples with the measured state on the path; return the samples."""
    g = np.zeros((3, path.n))
    out = []
    sc.reset()
    for k in range(n):
        x, xdot = _state(sc)
        path.evaluate(x, g)
        out.append(sc.sample(k, k * T, g[0].copy(), g[1] * xdot))
    return out


def test_registry_and_config_know_the_peers(tmp_path):
    assert set(PEERS) <= set(scalers.names())
    for name in ONLINE + ("toppra",):
        assert "torque_margin" in {o.name for o in scalers.options_of(name)}
    text = (EXPERIMENTS / "paper_cartesian.toml").read_text()
    text = text.replace("duration = 14.0", "duration = 0.05")
    text += '\n[[run]]\nname = "rk"\nscaler = "ruckig"\noptions = { torque_margin = 0.1 }\n'
    text += '\n[[run]]\nname = "tp"\nscaler = "toppra"\noptions = { grid_points = 201 }\n'
    (tmp_path / "cartesian_planar.xml").write_text((REPO_ROOT / "models" / "cartesian_planar.xml").read_text())
    cfg = tmp_path / "peers.toml"
    cfg.write_text(text)
    e = load_experiment(cfg)
    assert e.run("rk").options == {"torque_margin": 0.1}
    assert e.run("tp").options == {"torque_margin": 0.0, "grid_points": 201}  # effective: defaults filled in


# --- symmetric ---------------------------------------------------------------------------


def test_symmetric_law_is_law_c_with_symmetric_bounds():
    """The symmetric filter's own law equals the ATLS law C (18)-(30) fed with U^- = -U^+."""
    rng = np.random.default_rng(11)
    T = 1e-3
    for _ in range(20000):
        U = float(rng.uniform(0.01, 20))
        rdot = float(rng.uniform(0, 2))
        v_max = math.inf if rng.random() < 0.1 else float(rdot + rng.uniform(0, 2))
        y = float(rng.normal(0, 10 ** rng.uniform(-8, 0)))
        ydot = float(rng.normal(0, 10 ** rng.uniform(-6, 0)))
        a = symmetric_law(y, ydot, rdot, U, 0.0, v_max, T)
        b = control_law(y, ydot, rdot, -U, U, 0.0, v_max, T)
        assert -U <= a <= U
        assert a == pytest.approx(b, rel=1e-12, abs=1e-12 * U)


def test_symmetric_filter_uses_only_the_symmetric_range():
    f = SymmetricFilter(1e-3)
    b = Bounds(-3.0, 1.0, 0.0, 0.5)
    us = []
    for _ in range(4000):
        s = f.step(1.0, 0.0, b)
        us.append(s.xddot)
    assert max(us) <= 1.0 and min(us) >= -1.0  # min(|U^-|, U^+) = 1, not 3
    assert min(us) < -0.99  # and the braking side uses all of it
    assert f.x == pytest.approx(1.0, abs=1e-12) and f.xdot == pytest.approx(0.0, abs=1e-12)


# --- the online peers on the paper's robot, ideal plant ---------------------------------------


@pytest.mark.parametrize("name", ONLINE)
@pytest.mark.parametrize("time_scale", [1.0, 0.25])
def test_online_peer_keeps_the_kbe_bounds(paper, name, time_scale):
    """xddot in [U^-, U^+] where the range is feasible; xdot >= 0; xdot_{k+1} within the bound
    given at k, or the path brakes as hard as the torques allow."""
    e, s = paper
    tl = paper_timelaw(time_scale)
    sc = scalers.build(name, dataclasses.replace(_context(s), timelaw=tl))
    T = e.sample_time
    n = int(round((8.0 * time_scale + 5.0) / T))
    out = ideal_loop(sc, s.path, T, n)
    for k in range(n - 1):
        ps, nxt = out[k], out[k + 1]
        b = ps.bounds
        assert math.isfinite(ps.x) and math.isfinite(ps.xdot) and math.isfinite(ps.xddot)
        assert ps.xdot >= -1e-12
        assert nxt.xdot == pytest.approx(ps.xdot + T * ps.xddot, abs=1e-12)
        if b.u_min <= b.u_max:
            tol = 1e-9 * max(1.0, abs(b.u_min), abs(b.u_max))
            assert b.u_min - tol <= ps.xddot <= b.u_max + tol, (k, ps)
            assert nxt.xdot <= max(b.v_max, ps.xdot + T * b.u_min) + 1e-9
            if name == "symmetric" and b.u_min < 0 < b.u_max:
                assert abs(ps.xddot) <= min(-b.u_min, b.u_max) * (1 + 1e-12)
    assert out[-1].x >= s.path.x_end - 1e-6  # every peer gets to the end


class _StubKBE:
    """A KBE that hands out given bounds: the degenerate cases the real one produces."""

    def __init__(self, seq):
        self.seq, self.i = seq, 0

    def evaluate(self, x, xdot, q, qdot):
        b = self.seq[min(self.i, len(self.seq) - 1)]
        self.i += 1
        return b

    def terms(self):
        return None


DEGENERATE = [
    Bounds(-2.0, 1.0, 0.0, 0.5),
    Bounds(math.nan, math.nan, 0.0, math.nan),  # NaN: keep the previous
    Bounds(-2.0, 1.0, 0.0, math.inf),  # Gamma' = 0: no velocity bound
    Bounds(0.5, 3.0, 0.0, 2.0),  # the range excludes zero: must accelerate
    Bounds(-3.0, -0.5, 0.0, 2.0),  # must brake
    Bounds(2.0, -1.0, 0.0, 1.0),  # empty range
    Bounds(-math.inf, math.inf, 0.0, 1.0),  # infinite bounds
    Bounds(-2.0, 1.0, 0.0, -1.0),  # empty velocity range
    Bounds(-2.0, 1.0, 0.0, 0.3),
]


@pytest.mark.parametrize("name", ONLINE)
def test_online_peer_survives_degenerate_bounds(paper, name):
    e, s = paper
    sc = scalers.build(name, _context(s))
    rng = np.random.default_rng(5)
    seq = [DEGENERATE[int(i)] for i in rng.integers(0, len(DEGENERATE), 3000)]
    sc.kbe = _StubKBE(seq)
    out = ideal_loop(sc, s.path, e.sample_time, len(seq))
    for ps, b in zip(out, seq):
        assert all(math.isfinite(v) for v in (ps.x, ps.xdot, ps.xddot))
        if b.u_min <= b.u_max and math.isfinite(b.u_min) and math.isfinite(b.u_max):
            if name != "dahl_nielsen":  # dahl_nielsen stops rather than reverse (documented)
                assert b.u_min - 1e-9 <= ps.xddot <= b.u_max + 1e-9
        if not any(math.isnan(v) for v in b):  # NaN bounds: the previous ones are kept
            assert ps.infeasible == (b.u_max < b.u_min)
    if name == "dahl_nielsen":
        assert min(p.xdot for p in out) >= 0.0


# --- dahl_nielsen --------------------------------------------------------------------------


@pytest.mark.parametrize("law", [paper_timelaw(), paper_timelaw(0.25),
                                 Trapezoidal(1.0, 4.0, 40.0), Trapezoidal(2.0, 1.0, 2.0, t_start=0.5)],
                         ids=["paper", "paper_fast", "trapezoid", "trapezoid_idle_start"])
def test_time_law_inverse(law):
    inv = TimeLawInverse(law, 1e-3)
    x0 = law.evaluate(0.0)[0]
    xs = np.linspace(x0, law.r_end, 2001)
    for x in xs:
        tau, v, a = inv(float(x))
        r, rd, rdd = law.evaluate(tau)
        assert 0.0 <= tau <= law.t_end
        if x < law.r_end:
            assert r == pytest.approx(x, abs=1e-9)
            assert v == pytest.approx(rd, rel=1e-6, abs=1e-6)
    if isinstance(law, Trapezoidal) and law.t0 > 0:
        inv.reset()
        tau, v, a = inv(x0)  # the idle start is skipped: the plan moves on at once
        assert tau == pytest.approx(law.t0, abs=1e-6) and a == pytest.approx(law.a)


def test_dahl_nielsen_follows_the_planned_velocity_of_its_position(paper):
    """Where no bound clips it, u = a_p(x) + (v_p(x) - xdot) / T, so xdot = rdot(r^{-1}(x)) a sample later;
    the delay t - r^{-1}(x) grows where the bound binds and never shrinks while the plan is feasible
    (here: before r's velocity jump at 6 s, which the torques cannot follow)."""
    e, s = paper
    sc = scalers.build("dahl_nielsen", _context(s))
    T = e.sample_time
    out = ideal_loop(sc, s.path, T, 5800)
    inv = TimeLawInverse(s.timelaw, T)
    plan = [inv(ps.x) for ps in out]
    lags = np.array([k * T - p[0] for k, p in enumerate(plan)])
    free = 0
    for k in range(1, len(out)):
        prev, b = out[k - 1], out[k - 1].bounds
        _, v_prev, a_prev = plan[k - 1]
        u_des = a_prev + (v_prev - prev.xdot) / T
        if b.u_min < u_des < b.u_max and prev.xdot + T * u_des < b.v_max:
            free += 1
            assert prev.xddot == pytest.approx(u_des, rel=1e-12, abs=1e-12)
            assert out[k].xdot == pytest.approx(plan[k][1], abs=1e-3)
    assert free > 0.5 * len(out)
    assert np.all(np.diff(lags) >= -1e-6)  # the delay never shrinks (to the accuracy of r^{-1} near rest)
    assert lags[-1] > 0.2  # the time lost at x = pi (xdot^+ = 0.8125 < pi/3) is kept


# --- ruckig ----------------------------------------------------------------------------------


def test_ruckig_waits_when_the_target_is_behind(paper):
    e, s = paper
    sc = scalers.build("ruckig", _context(s))
    sc.kbe = _StubKBE([Bounds(-2.0, 1.0, 0.0, 1.0)])
    sc.reset()
    sc.x, sc.xdot = 1.0, 0.8
    sc.timelaw = PiecewisePolynomial([0.0, 100.0], [[0.5, 0.0]])  # r = 0.5, behind x
    ps = sc.sample(0, 0.0, np.zeros(2), np.zeros(2))
    assert ps.xddot == pytest.approx(-2.0)  # braking at U^-
    for k in range(1, 1000):
        ps = sc.sample(k, k * 1e-3, np.zeros(2), np.zeros(2))
    assert sc.xdot == pytest.approx(0.0, abs=1e-12) and sc.behind > 0 and sc.errors == 0


# --- toppra ----------------------------------------------------------------------------------


def test_toppra_paper_optimum(paper):
    e, s = paper
    sc = scalers.build("toppra", _context(s))
    prof = sc.profile
    assert prof.duration == pytest.approx(6.03, abs=0.01)  # library-notes.md: 6.03 s
    assert sc.precompute_s > 0
    assert prof.torque_excess_rel <= 1e-8
    # playback: continuous, rest to rest, derivatives consistent
    ts = np.linspace(0, prof.duration + 0.5, 20001)
    xs = np.array([prof.evaluate(float(t)) for t in ts])
    assert xs[0, 0] == s.path.x_start and xs[0, 1] == 0.0
    assert xs[-1].tolist() == [s.path.x_end, 0.0, 0.0]
    assert np.all(xs[:, 1] >= 0) and np.all(np.diff(xs[:, 0]) >= 0)
    dt = ts[1] - ts[0]
    np.testing.assert_allclose(np.diff(xs[:, 0]) / dt, 0.5 * (xs[1:, 1] + xs[:-1, 1]), atol=2e-3)
    ps = sc.sample(100, 0.1, np.zeros(2), np.zeros(2))
    assert ps.terms is not None and (ps.x, ps.xdot, ps.xddot) == prof.evaluate(0.1)


def test_toppra_friction_enters_the_torque_constraint(arm):
    """With strong viscous friction the final profile keeps (6) with friction included, where
    a profile that leaves friction out does not: the fixed-point iteration is needed and works."""
    e, s = arm
    lim = s.robot.limits
    dyn = InverseDynamics(s.robot, friction_scale=20.0)  # F = diag(4, 2) N m s/rad
    prof = time_optimal_profile(s.path, dyn, lim, grid_points=801)
    assert prof.iterations > 2
    assert prof.torque_excess_rel <= 1e-6
    # joint velocities within (7) at the gridpoints
    g = path_dynamics(dyn, s.path, s.robot.limits, prof.ss)
    qd = np.array([s.path.evaluate(float(x), np.zeros((3, 2)))[1] for x in prof.ss]) * prof.sd[:, None]
    assert np.all(qd <= lim.qdot_max * (1 + 1e-6)) and np.all(qd >= lim.qdot_min * (1 + 1e-6))
    # the same computation with friction left out, then checked with it
    naive = time_optimal_profile(s.path, InverseDynamics(s.robot, friction_scale=0.0), lim, grid_points=801)
    _, naive_rel = _torque_residual(naive, g, lim.tau_min, lim.tau_max)
    assert naive_rel > 0.01
    assert prof.duration > naive.duration  # friction costs time here
    # friction is linear in sdot: the torques of the final profile, recomputed directly
    u = prof.u[:, None]
    x = prof.sd[:-1, None]
    tau = g.a[:-1] * u + g.b[:-1] * x ** 2 + g.f[:-1] * x + g.g[:-1]
    G = np.zeros((3, 2))
    for i in range(0, len(prof.ss) - 1, 97):
        s.path.evaluate(float(prof.ss[i]), G)
        direct = dyn.tau(G[0].copy(), G[1] * x[i, 0], G[2] * x[i, 0] ** 2 + G[1] * u[i, 0])
        np.testing.assert_allclose(tau[i], direct, rtol=1e-9, atol=1e-9)


# --- every peer on the 2R arm with gravity, closed loop ---------------------------------------


@pytest.fixture(scope="module")
def arm_feasible(arm):
    """The 2R arm on its spline with a time-law slow enough to be followed (r ends at 3.03 s;
    the acceleration range still excludes zero for 0.17 s: gravity must be braked against)."""
    e, s = arm
    e2 = dataclasses.replace(e, duration=3.6, timelaw=KindSpec("trapezoidal", {"end": 1.0, "velocity": 0.35,
                                                                                "accel": 2.0}))
    return e2, prepare(e2)


@pytest.mark.slow
@pytest.mark.parametrize("name", PEERS)
def test_peer_runs_on_an_arm_with_gravity(arm_feasible, name):
    e, s = arm_feasible
    res = run(s, RunSpec(name, name))
    m = res.metrics
    assert m.finite and m.samples == s.n_samples
    assert m.t_complete is not None
    assert m.e_max < 5e-3
    if name in ONLINE:
        assert m.zero_excluded_s > 0.1
        assert m.torque_excess <= 1e-6  # the KBE's bounds include gravity and feedback
        assert m.accel_bound_violation <= 1e-9
        assert m.t_complete <= s.timelaw.t_end + 0.1
    else:
        assert m.t_complete < s.timelaw.t_end  # the optimum is faster than r


# --- the shared pieces (atls/core/pathfilter.py) in the peers ---------------------------------------

EXTREME = [
    Bounds(-2.0, 1.0, math.inf, 0.5),  # wrong-side infinite lower velocity bound: keeps the previous
    Bounds(-2.0, 1.0, 0.0, -math.inf),  # wrong-side infinite upper velocity bound
    Bounds(-2.0, 1.0, 1e306, 1e306),  # beyond V_LIMIT: counts as infinite
    Bounds(1.0, -1.0, 1e306, 0.0),  # empty range, huge bound (issue 12, defect 2)
    Bounds(-1e-200, 1.0, 0.0, 0.5),  # tiny counts as zero
    Bounds(-1e-8, math.inf, 0.0, 0.5),  # acceleration bounds 1e17 apart
    Bounds(1e12, 2e12, 0.0, math.inf),  # beyond the old cap
    Bounds(-2.0, 1.0, 0.0, 0.3),
]


def test_peers_are_built_from_the_shared_pieces(paper):
    from atls.core.pathfilter import BoundConditioner, PathState, ReferenceHold

    _, s = paper
    f = SymmetricFilter(1e-3)
    assert isinstance(f.held, BoundConditioner) and isinstance(f.ref, ReferenceHold)
    assert isinstance(f.state, PathState)
    for name in ("dahl_nielsen", "ruckig"):
        sc = scalers.build(name, _context(s))
        assert isinstance(sc.held, BoundConditioner) and isinstance(sc.state, PathState)


@pytest.mark.parametrize("name", ONLINE)
def test_online_peer_survives_extreme_bounds(paper, name):
    """The conditioning the peers used to write for themselves (HeldBounds) missed the wrong-side
    infinite velocity bound; the shared one covers it, and the huge and tiny values."""
    e, s = paper
    sc = scalers.build(name, _context(s))
    rng = np.random.default_rng(6)
    seq = [EXTREME[int(i)] for i in rng.integers(0, len(EXTREME), 2000)]
    sc.kbe = _StubKBE(seq)
    out = ideal_loop(sc, s.path, e.sample_time, len(seq))
    assert all(math.isfinite(v) for ps in out for v in (ps.x, ps.xdot, ps.xddot))


def test_symmetric_filter_conditions_as_the_atls_filter():
    """NaN or wrong-side infinite bounds keep the previous value, a non-finite reference is
    extrapolated (it used to be replaced by the filter's own state): with symmetric bounds the
    symmetric filter and the ATLS filter are the same filter, sample for sample."""
    from atls.core.filter import ATLSFilter

    T = 1e-3
    f, g = SymmetricFilter(T, 0.2), ATLSFilter(T, 0.2)
    rng = np.random.default_rng(7)
    r, rdot = 0.5, 0.3
    for _ in range(3000):
        U = float(rng.uniform(0.5, 3.0))
        b = Bounds(-U, U, float(rng.choice([0.0, math.inf, math.nan])), float(rng.choice([1.0, -math.inf, math.nan])))
        rr = math.nan if rng.random() < 0.05 else r
        a, c = f.step(rr, rdot, b), g.step(rr, rdot, b)
        assert a.infeasible == c.infeasible
        assert a.xddot == pytest.approx(c.xddot, rel=1e-9, abs=1e-9 * U)
        r += T * rdot
    assert f.x == pytest.approx(g.x, abs=1e-9)


def test_symmetric_filter_keeps_the_velocity_bound_with_a_huge_range():
    f = SymmetricFilter(0.01, 0.0, compensated=True)
    for _ in range(300):
        f.step(5.0, 0.0, Bounds(-1e9, math.inf, -1.0, 3.0))
        assert f.xdot <= 3.0 * (1 + 1e-12)
