"""The look-ahead: the path's controllable velocity (atls/core/lookahead.py) and the
``atls_lookahead`` scaler (atls/scalers/atls_lookahead.py).

Unit checks of the backward pass (the dynamics along the path, the profile
within the KBE's velocity bound and decelerable from grid point to grid point,
the grid error by refinement), then end to end from ``summary.json``: on every
'too fast' experiment the look-ahead keeps every bound and finishes within 5 %
of the offline optimum, where plain ``atls`` loses the path; on the paper's
experiment it changes neither the completion time nor e_max for the worse;
and its torque margin shows on the paper's noise case.
"""

from __future__ import annotations

from pathlib import Path

import dataclasses
import io
import json
import math

import numpy as np
import pytest

from atls import scalers
from atls.cli import run_experiment
from atls.experiment.config import load_experiment
from atls.experiment.spec import RunSpec
from atls.core.lookahead import (
    DEFAULT_GRID,
    DEFAULT_MARGIN,
    acceleration_range,
    controllable_velocity,
    optimal_time,
    path_dynamics,
)
from atls.core.dynamics import Limits
from atls.sim.robots import InverseDynamics
from atls.experiment.prepare import prepare

REPO_ROOT = Path(__file__).resolve().parents[1]

EXPERIMENTS = REPO_ROOT / "experiments"
TOO_FAST = sorted(p for p in EXPERIMENTS.glob("*too_fast*.toml"))
"""Every 'too fast' experiment there is (the look-ahead's own cases)."""

VELOCITY_TOL_REL = 1e-4
"""Stated tolerance on ``xdot_k <= xdot^+(x_k)`` (metric ``velocity_bound_excess_rel``)
for ``atls_lookahead``.  The bound it gives the filter anticipates the fall of
``v_c`` over the coming step, so the one-sample lag of a moving bound (about
``T xdot |d xdot^+ / dx|``, 1.7e-3 on the paper's experiment for ``atls``) is
gone; what is left is the curvature of the KBE's bound between the look-ahead's
grid points, where ``v_c`` meets it: O(Delta^2), 3e-6 measured on both 'too fast'
cases with the default grid (1.2e-5 with half the grid points)."""

TORQUE_TOL = 1e-9
"""Relative tolerance on a torque bound (as the paper's regression)."""


def _prepared(cfg):
    e = load_experiment(cfg)
    s = prepare(e)
    return e, s, InverseDynamics(s.robot)


@pytest.fixture(scope="module", params=TOO_FAST, ids=lambda p: p.stem)
def too_fast(request):
    return _prepared(request.param)


@pytest.fixture(scope="module")
def paper():
    return _prepared(EXPERIMENTS / "paper_cartesian.toml")


@pytest.fixture(scope="module")
def arm():
    return _prepared(EXPERIMENTS / "planar_2r_too_fast.toml")


def test_too_fast_cases_exist():
    names = {p.stem for p in TOO_FAST}
    assert "cartesian_too_fast" in names
    assert "planar_2r_too_fast" in names


# --- the dynamics along the path -----------------------------------------------------------


@pytest.mark.parametrize("cfg", ["paper_cartesian", "planar_2r_too_fast"])
def test_path_dynamics_are_the_inverse_dynamics(cfg):
    """``tau(Gamma, Gamma' v, Gamma'' v^2 + Gamma' u) = a u + b v^2 + f v + g``, gravity and
    coupled inertia included (the 2R arm), at random points, velocities and accelerations."""
    e, s, dyn = _prepared(EXPERIMENTS / f"{cfg}.toml")
    rng = np.random.default_rng(7)
    x = rng.uniform(s.path.x_start, s.path.x_end, 40)
    pd = path_dynamics(dyn, s.path, s.robot.limits, x)
    gam = np.zeros((3, s.path.n))
    for i, xi in enumerate(x):
        s.path.evaluate(float(xi), gam)
        for v, u in rng.normal(0.0, 2.0, (5, 2)):
            want = dyn.tau(gam[0], gam[1] * v, gam[2] * v * v + gam[1] * u)
            np.testing.assert_allclose(pd.torque(i, v, u), want, rtol=1e-10, atol=1e-10)
    if cfg == "planar_2r_too_fast":
        assert np.all(np.abs(pd.g).max(axis=0) > 1.0)  # gravity loads both joints
        assert abs(dyn.mass_matrix(np.array([0.3, 0.5]))[0, 1]) > 0.1  # coupled inertia


def test_cartesian_coefficients_closed_form(paper):
    """The paper's robot: ``H = diag(m1 + m2, m2)``, no gravity: ``a = H Gamma'``,
    ``b = H Gamma''``, ``f = F Gamma'``, ``g = 0``."""
    e, s, dyn = paper
    x = np.linspace(0.0, 2 * np.pi, 13)
    pd = path_dynamics(dyn, s.path, s.robot.limits, x)
    h = np.array([23.90 + 3.88, 3.88])
    fr = np.array([1.5e-3, 2.8e-3])
    g1 = np.stack([0.4 * np.sin(x), 0.8 * np.cos(x)], axis=1)
    g2 = np.stack([0.4 * np.cos(x), -0.8 * np.sin(x)], axis=1)
    np.testing.assert_allclose(pd.a, h * g1, atol=1e-12)
    np.testing.assert_allclose(pd.b, h * g2, atol=1e-12)
    np.testing.assert_allclose(pd.f, fr * g1, atol=1e-15)
    np.testing.assert_allclose(pd.g, 0.0, atol=1e-12)
    with np.errstate(divide="ignore"):
        cap = np.minimum(0.65 / np.abs(g1[:, 0]), 0.65 / np.abs(g1[:, 1]))
    np.testing.assert_allclose(pd.cap, cap, rtol=1e-12)


# --- the profile ---------------------------------------------------------------------------


def _decelerable(cv, i: int, v: float) -> bool:
    """From ``(x_i, v)`` some feasible ``u`` (checked joint by joint, not by the quadratics
    the backward pass solves) reaches ``x_{i+1}`` at a velocity in ``[lo_{i+1}, hi_{i+1}]``."""
    u_min, u_max = acceleration_range(cv.dynamics, i, v, cv.tau_lo, cv.tau_hi)
    c2 = 0.5 / cv.dx
    lo = max(u_min, (cv.lo[i + 1] ** 2 - v * v) * c2)
    hi = min(u_max, (cv.hi[i + 1] ** 2 - v * v) * c2)
    return lo <= hi + 1e-9 * max(1.0, abs(lo), abs(hi))


def test_profile_within_bound_decelerable_and_largest(too_fast):
    """Never above the KBE's velocity bound; from ``v_c(x_i)`` the next grid point's
    ``v_c`` is reachable with a feasible deceleration; and a velocity 1e-6 above
    ``v_c(x_i)`` is not (it is the largest); each controllable set one interval."""
    e, s, dyn = too_fast
    cv = controllable_velocity(dyn, s.path, s.robot.limits)
    assert cv.n_segments == DEFAULT_GRID and cv.margin == DEFAULT_MARGIN
    assert cv.components == 1
    assert np.all(cv.lo == 0.0)
    assert np.all(cv.hi <= cv.cap)
    assert cv.hi[-1] == 0.0 and cv(s.path.x_end) == 0.0 and cv(s.path.x_end + 1.0) == 0.0
    top = 10.0 * cv.cap[np.isfinite(cv.cap)].max()
    for i in range(cv.n_segments):
        v = float(cv.hi[i])
        assert _decelerable(cv, i, v), (i, cv.x[i], v)
        if v < min(cv.cap[i], top) * (1 - 1e-9):
            assert not _decelerable(cv, i, v * (1 + 1e-6) + 1e-12), (i, cv.x[i], v)
    # between grid points v_c^2 is linear in x
    xm = 0.5 * (cv.x[:-1] + cv.x[1:])
    vm = np.array([cv(float(x)) for x in xm])
    np.testing.assert_allclose(vm**2, 0.5 * (cv.hi[:-1] ** 2 + cv.hi[1:] ** 2), rtol=1e-9, atol=1e-12)


def test_profile_states_have_an_acceleration_range(arm):
    """Above the torque-limited maximum velocity the acceleration range is empty: no
    such state is controllable.  Checked on the arm (coupled inertia, gravity), also
    with the free end."""
    e, s, dyn = arm
    for v_end in (0.0, math.inf):
        cv = controllable_velocity(dyn, s.path, s.robot.limits, v_end=v_end)
        for i in range(cv.n_segments + 1):
            u_min, u_max = acceleration_range(cv.dynamics, i, float(cv.hi[i]), cv.tau_lo, cv.tau_hi)
            assert u_min <= u_max + 1e-9 * max(1.0, abs(u_min))
    assert cv.hi[-1] > 0.0  # the free end


def test_margin_shrinks_the_profile(too_fast):
    e, s, dyn = too_fast
    lim = s.robot.limits
    v = {m: controllable_velocity(dyn, s.path, lim, margin=m).hi for m in (0.0, 0.1, 0.3)}
    assert np.all(v[0.1] <= v[0.0] * (1 + 1e-12)) and np.all(v[0.3] <= v[0.1] * (1 + 1e-12))
    assert np.any(v[0.3] < v[0.0] * 0.95)


def _l1_of_inverse(a, b, xs) -> float:
    """``int |1/v_a - 1/v_b| dx / int 1/v_b dx``: the difference in the time it takes
    to ride each profile (the norm that matters to the motion; ``v_c`` itself jumps
    where the path almost stops in joint space, so it converges in L1, not uniformly)."""
    ia = 1.0 / np.array([a(float(x)) for x in xs])
    ib = 1.0 / np.array([b(float(x)) for x in xs])
    return float(np.abs(ia - ib).mean() / ib.mean())


def test_grid_error_bound(too_fast):
    """Refining the grid, the controllable velocity converges (first order in Delta);
    the error of the default grid, estimated from the refinement, is bounded."""
    e, s, dyn = too_fast
    lim = s.robot.limits
    grids = (500, 1000, 2000, 4000)
    cvs = {n: controllable_velocity(dyn, s.path, lim, n_grid=n) for n in grids}
    xs = np.linspace(s.path.x_start, s.path.x_end, 12001)[:-1] + 0.5 * (s.path.x_end - s.path.x_start) / 12000
    d = {n: _l1_of_inverse(cvs[n], cvs[2 * n], xs) for n in grids[:-1]}
    print(f"{e.name}: L1 difference of 1/v_c between N and 2N segments: "
          + ", ".join(f"N={n}: {d[n]:.2e}" for n in d))
    assert d[1000] <= 0.6 * d[500] and d[2000] <= 0.6 * d[1000]  # first-order convergence
    # first order: err(N) = C / N = 2 |v_N - v_2N|
    err_default = 2.0 * d[DEFAULT_GRID]
    assert err_default <= 5e-3, err_default
    # the fastest motion under the profile converges too
    t = {n: optimal_time(cvs[n]) for n in grids}
    assert abs(t[2000] - t[4000]) <= 2e-3 * t[4000], t
    if e.name == "cartesian_too_fast":  # a smooth profile: uniform convergence on the grid
        sup = {n: float(np.max(np.abs(cvs[n].hi - cvs[2 * n].hi[::2]))) for n in grids[:-1]}
        assert sup[2000] <= 0.6 * sup[1000]
        assert 2.0 * sup[2000] <= 1e-3 * cvs[4000].hi.max(), sup


def test_discretisation_torque_error_is_within_the_margin(paper):
    """Along ``v_c`` with each segment's own deceleration, the torque at the segment's
    *end* (where the backward pass does not check it) leaves the shrunk range by
    first-order amounts only, a small part of the margin (paper's ellipse: smooth)."""
    e, s, dyn = paper
    lim = s.robot.limits
    half = 0.5 * (lim.tau_max - lim.tau_min)
    worst = {}
    for n in (1000, 2000):
        cv = controllable_velocity(dyn, s.path, lim, n_grid=n)
        pd, v, u = cv.dynamics, cv.hi, cv.u
        w = 0.0
        for i in range(n):
            u_min, u_max = acceleration_range(pd, i, float(v[i]), cv.tau_lo, cv.tau_hi)
            if not u_min - 1e-9 <= u[i] <= u_max + 1e-9:
                continue  # v_c rises faster than the robot can follow: the motion falls below it
            tau = pd.torque(i + 1, float(v[i + 1]), float(u[i]))
            w = max(w, float(np.max(np.maximum(tau - cv.tau_hi, cv.tau_lo - tau) / half)))
        worst[n] = w
    assert worst[2000] <= 0.6 * worst[1000] + 1e-12
    assert worst[DEFAULT_GRID] <= 0.1 * DEFAULT_MARGIN, worst


def test_optimal_time_matches_toppra(too_fast):
    """With margin 0 the forward pass under ``v_c`` is the time-optimal time: it agrees
    with TOPP-RA (the ``toppra`` peer: another discretisation, another solver)."""
    toppra_peer = pytest.importorskip("atls.scalers.toppra")
    e, s, dyn = too_fast
    lim = s.robot.limits
    mine = optimal_time(controllable_velocity(dyn, s.path, lim, margin=0.0, n_grid=4000))
    theirs = toppra_peer.time_optimal_profile(s.path, dyn, lim, grid_points=2001).duration
    print(f"{e.name}: optimal time {mine:.4f} s (look-ahead's pass), {theirs:.4f} s (TOPP-RA)")
    assert mine == pytest.approx(theirs, rel=1e-2)


def test_unholdable_path_raises(arm):
    """Torque bounds below the arm's gravity load: no controllable velocity anywhere."""
    e, s, dyn = arm
    lim = s.robot.limits
    weak = Limits(lim.tau_min * 0.05, lim.tau_max * 0.05, lim.qdot_min, lim.qdot_max)
    with pytest.raises(ValueError, match="cannot be followed"):
        controllable_velocity(dyn, s.path, weak)


def test_bad_arguments(paper):
    e, s, dyn = paper
    with pytest.raises(ValueError, match="margin"):
        controllable_velocity(dyn, s.path, s.robot.limits, margin=1.0)
    with pytest.raises(ValueError, match="n_grid"):
        controllable_velocity(dyn, s.path, s.robot.limits, n_grid=0)
    with pytest.raises(ValueError, match="v_end"):
        controllable_velocity(dyn, s.path, s.robot.limits, v_end=math.nan)


# --- the scaler ----------------------------------------------------------------------------


def test_scaler_registered_with_options(tmp_path, paper):
    assert "atls_lookahead" in scalers.names()
    assert {o.name: o.kind for o in scalers.options_of("atls_lookahead")} == {
        "torque_margin": float, "compensated": bool, "lookahead_margin": float, "lookahead_grid": int,
        "stop_at_end": bool}
    text = (EXPERIMENTS / "paper_cartesian.toml").read_text()
    text += ('\n[[run]]\nname = "la"\nscaler = "atls_lookahead"\n'
             'options = { lookahead_margin = 0.2, lookahead_grid = 500, stop_at_end = false }\n')
    cfg = tmp_path / "la.toml"
    cfg.write_text(text)
    assert load_experiment(cfg).run("la").options == {  # the effective options: defaults filled in
        "torque_margin": 0.0, "compensated": True, "lookahead_margin": 0.2, "lookahead_grid": 500,
        "stop_at_end": False}
    e, s, dyn = paper
    ctx = s.context(dyn)
    for bad in ({"lookahead_margin": 1.0}, {"lookahead_margin": -0.1}, {"lookahead_grid": 0},
                {"stop_at_end": 1}):
        with pytest.raises(ValueError):
            scalers.build("atls_lookahead", ctx, bad)
    # the look-ahead's margin is a fraction of the KBE's (already shrunk) range
    sc = scalers.build("atls_lookahead", ctx, {"torque_margin": 0.2, "lookahead_margin": 0.25,
                                               "lookahead_grid": 200})
    assert sc.kbe.tau_max == pytest.approx([12.0, 12.0])
    np.testing.assert_allclose(sc.profile.tau_hi, [9.0, 9.0])
    assert sc.precompute_s > 0.0


def test_precompute_time(too_fast):
    """The controllable velocity is computed once per run, before it: its time."""
    e, s, dyn = too_fast
    sc = scalers.build("atls_lookahead", s.context(dyn))
    print(f"{e.name}: controllable velocity on {DEFAULT_GRID} segments in {sc.precompute_s * 1e3:.0f} ms")
    assert sc.precompute_s < 5.0


def test_scaler_reset_and_bound_logged(paper):
    """The scaler restarts at the path's start; it logs ``min(KBE's xdot^+, v_c(x))``
    and hands the filter no more than that."""
    e, s, dyn = paper
    sc = scalers.build("atls_lookahead", s.context(dyn))
    g = np.zeros((3, 2))
    for k in range(3000):
        x, xdot = sc.filter.state
        s.path.evaluate(x, g)
        ps = sc.sample(k, k * e.sample_time, g[0].copy(), g[1] * xdot)
        assert ps.bounds.v_max == min(sc.kbe.evaluate(x, xdot, g[0], g[1] * xdot).v_max, sc.profile(x))
        assert ps.xdot <= ps.bounds.v_max * (1 + 1e-12)
    sc.reset()
    assert sc.filter.state == (s.path.x_start, 0.0)


# --- end to end, from summary.json ---------------------------------------------------------


def _summary(experiment, runs, out) -> dict[str, dict]:
    e = dataclasses.replace(experiment, runs=tuple(runs))
    run_experiment(prepare(e), out, True, figures=False, recording=False, stream=io.StringIO())
    summary = json.loads((out / e.name / "summary.json").read_text())
    return {r["name"]: r for r in summary["runs"]}


def _plain(experiment, scaler: str) -> RunSpec:
    """The experiment's own noise-free run of ``scaler`` if it has one, else the defaults."""
    for r in experiment.runs:
        if r.scaler == scaler and r.noise is None and r.mass_scale == 1.0 and r.friction_scale == 1.0:
            return RunSpec(scaler, scaler, dict(r.options))
    return RunSpec(scaler, scaler)


@pytest.fixture(scope="module", params=TOO_FAST, ids=lambda p: p.stem)
def too_fast_runs(request, tmp_path_factory):
    e = load_experiment(request.param)
    runs = [_plain(e, "atls"), RunSpec("atls_lookahead", "atls_lookahead")]
    have_toppra = "toppra" in scalers.names()
    if have_toppra:
        runs.append(_plain(e, "toppra"))
    rows = _summary(e, runs, tmp_path_factory.mktemp("too_fast"))
    s = prepare(e)
    if have_toppra:
        t_opt = rows["toppra"]["t_complete"]
    else:  # the offline optimum by the look-ahead's own forward pass (margin 0, fine grid)
        cv = controllable_velocity(InverseDynamics(s.robot), s.path, s.robot.limits, margin=0.0, n_grid=8000)
        t_opt = optimal_time(cv)
    tau_scale = float(np.max(np.maximum(s.robot.limits.tau_max, -s.robot.limits.tau_min)))
    return e, rows, t_opt, tau_scale


@pytest.mark.slow
def test_too_fast_lookahead_keeps_the_bounds(too_fast_runs):
    e, rows, t_opt, tau_scale = too_fast_runs
    la, plain = rows["atls_lookahead"], rows["atls"]
    ratio = plain["e_max"] / la["e_max"]
    print(f"{e.name}: atls e_max {plain['e_max']:.4g} m, atls_lookahead {la['e_max']:.4g} m "
          f"(ratio {ratio:.0f}); t_complete {la['t_complete']:.3f} s against the optimum "
          f"{t_opt:.3f} s (+{100 * (la['t_complete'] / t_opt - 1):.2f} %); "
          f"velocity_bound_excess_rel {la['velocity_bound_excess_rel']:.2e}")
    # plain atls loses the path here (the case is what it claims to be)
    assert plain["infeasible_s"] > 0.0 and plain["e_max"] > 0.05
    # the look-ahead: no torque bound crossed, xdot within xdot^+, never U^+ < U^-
    assert la["torque_excess"] <= TORQUE_TOL * tau_scale
    assert la["torque_saturation_s"] == 0.0
    assert la["velocity_bound_excess_rel"] <= VELOCITY_TOL_REL
    assert la["infeasible_s"] == 0.0 and la["first_infeasible_t"] is None
    assert la["accel_bound_violation"] <= 1e-9
    assert la["finite"]
    # as fast as the offline optimum, to 5 %; 100 times the tracking accuracy of plain atls
    assert la["t_complete"] is not None and la["t_complete"] <= 1.05 * t_opt
    assert ratio >= 100.0


@pytest.fixture(scope="module")
def paper_runs(tmp_path_factory):
    e = load_experiment(EXPERIMENTS / "paper_cartesian.toml")
    noise = e.run("filter_noise").noise
    runs = [
        RunSpec("atls", "atls"),
        RunSpec("atls_lookahead", "atls_lookahead"),
        RunSpec("atls_lookahead_rest_end", "atls_lookahead", {"stop_at_end": True}),
        RunSpec("atls_noise", "atls", noise=noise),
        # the margin's effect shows where the look-ahead is active: braking to rest at the end
        RunSpec("atls_lookahead_noise", "atls_lookahead", {"stop_at_end": True}, noise),
        RunSpec("atls_lookahead_noise_margin0", "atls_lookahead", {"lookahead_margin": 0.0, "stop_at_end": True},
                noise),
    ]
    return e, _summary(e, runs, tmp_path_factory.mktemp("paper"))


@pytest.mark.slow
def test_paper_same_completion_and_e_max(paper_runs):
    """Where r asks for no more than the robot can give, the look-ahead changes nothing
    that matters: with the default free end the completion time is atls's (to the
    sample), and e_max is no larger than 1.2 times atls's.  With the end at rest
    (stop_at_end = true) the motion stops at x_end instead of running past it (r stops
    abruptly at 8 s), which costs the braking from r's last speed pi/6: under 0.1 s."""
    e, rows = paper_runs
    plain, la, rest = rows["atls"], rows["atls_lookahead"], rows["atls_lookahead_rest_end"]
    print(f"paper: t_complete atls {plain['t_complete']:.3f} s, atls_lookahead {la['t_complete']:.3f} s "
          f"(end at rest {rest['t_complete']:.3f} s); e_max ratio to atls {la['e_max'] / plain['e_max']:.3f} "
          f"(end at rest {rest['e_max'] / plain['e_max']:.3f})")
    assert la["t_complete"] == pytest.approx(plain["t_complete"], abs=0.5 * e.sample_time)
    assert plain["t_complete"] < rest["t_complete"] <= plain["t_complete"] + 0.1
    assert rest["x_overshoot"] < 1e-3 < plain["x_overshoot"]
    for r in (la, rest):
        assert r["e_max"] <= 1.2 * plain["e_max"]
        assert r["torque_excess"] <= TORQUE_TOL * 15.0
        assert r["infeasible_s"] == 0.0
        assert r["velocity_bound_excess_rel"] <= VELOCITY_TOL_REL


@pytest.mark.slow
def test_paper_noise_margin_effect(paper_runs):
    """The paper's noise case (the filter_noise run's noise): the noise enters the KBE's
    range through the feedback terms (about +-4.4 N of +-15 N here), so with margin 0
    the filter cannot brake as hard as the look-ahead planned and overshoots ``v_c``
    (most at the stop at the path's end, with stop_at_end = true); the default margin keeps that fraction of
    the range in reserve and the overshoot shrinks by more than 5 times, and with it
    the joint-velocity reference's excess over (7)."""
    e, rows = paper_runs
    m0, md = rows["atls_lookahead_noise_margin0"], rows["atls_lookahead_noise"]
    print(f"paper noise: velocity_bound_excess margin 0: {m0['velocity_bound_excess']:.3g} rad/s, "
          f"margin {DEFAULT_MARGIN}: {md['velocity_bound_excess']:.3g} rad/s; velocity_ref_excess "
          f"{m0['velocity_ref_excess']:.3g} / {md['velocity_ref_excess']:.3g} m/s; "
          f"e_max_measured {m0['e_max_measured']:.4g} / {md['e_max_measured']:.4g} m "
          f"(atls {rows['atls_noise']['e_max_measured']:.4g} m)")
    assert md["velocity_bound_excess"] <= 0.2 * m0["velocity_bound_excess"]
    assert md["velocity_ref_excess"] <= 0.5 * m0["velocity_ref_excess"]
    for r in (m0, md):
        assert r["torque_excess"] <= TORQUE_TOL * 15.0
        assert r["infeasible_s"] == 0.0
        assert r["e_max_measured"] <= 1.2 * rows["atls_noise"]["e_max_measured"]
