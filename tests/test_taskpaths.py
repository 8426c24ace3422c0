"""Joint splines and task-space paths (IK): exact derivatives, the end effector on the task path."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest


from atls.core.paths import JointSpline
from atls.sim.robots import load_robot
from atls.sim.taskpaths import IKError, TaskEllipse, TaskLine

REPO_ROOT = Path(__file__).resolve().parents[1]

UR5 = load_robot(REPO_ROOT / "models" / "ur5.xml")
PANDA = load_robot(REPO_ROOT / "models" / "panda.xml")
P2R = load_robot(REPO_ROOT / "models" / "planar_2r.xml")


def fd_check(path, xs, h=1e-6, tol=2e-6):
    out = np.zeros((3, path.n))
    worst = 0.0
    for x in xs:
        g = path.evaluate(float(x), out).copy()
        gp = path.evaluate(float(x) + h, out).copy()
        gm = path.evaluate(float(x) - h, out).copy()
        scale = 1.0 + np.abs(g[1:]).max()
        worst = max(worst, np.abs((gp[0] - gm[0]) / (2 * h) - g[1]).max() / scale,
                    np.abs((gp[1] - gm[1]) / (2 * h) - g[2]).max() / scale)
    assert worst < tol, worst
    return worst


@pytest.fixture(scope="module")
def ur5_ellipse():
    return TaskEllipse(UR5, [0.0, -1.2, 1.6, -1.97, -1.57, 0.0], a=[0.12, 0, 0], b=[0, 0.2, 0])


@pytest.fixture(scope="module")
def panda_line():
    return TaskLine(PANDA, [0.0, -0.6, 0.0, -2.2, 0.0, 1.8, 0.785], displacement=[0.0, 0.4, -0.1])


def test_joint_spline_derivatives_and_waypoints():
    rng = np.random.default_rng(0)
    for n in (1, 2, 7):
        for bc in ("clamped", "natural", "not-a-knot"):
            w = rng.normal(size=(5, n))
            p = JointSpline(w, x_end=2.0, bc=bc)
            out = np.zeros((3, n))
            for i, x in enumerate(np.linspace(0, 2.0, 5)):
                np.testing.assert_allclose(p.evaluate(float(x), out)[0], w[i], atol=1e-12)
            # inside segments (the second derivative is continuous, the third jumps at knots)
            fd_check(p, rng.uniform(0.01, 1.99, 60))
            if bc == "clamped":
                assert np.all(p.evaluate(0.0, out)[1] == 0.0)


def test_joint_spline_bad_input():
    with pytest.raises(ValueError):
        JointSpline([[0.0, 1.0]])
    with pytest.raises(ValueError):
        JointSpline([[0.0], [1.0]], x_end=0.0)
    with pytest.raises(ValueError):
        JointSpline([[0.0], [1.0]], bc="periodic")


def test_task_ellipse_on_ur5(ur5_ellipse):
    p = ur5_ellipse
    err = p.max_task_error()
    print(f"UR5 task ellipse: largest distance of FK(Gamma(x)) from p(x): {err:.3g} m")
    assert err < 1e-5
    rng = np.random.default_rng(1)
    fd_check(p, rng.uniform(0.05, 2 * np.pi - 0.05, 80), tol=1e-5)
    # the start is the pose at q_start, the ellipse returns to it
    np.testing.assert_allclose(p.task_point(0.0), p.task_point(2 * np.pi), atol=1e-12)
    out = np.zeros((3, 6))
    np.testing.assert_allclose(p.evaluate(0.0, out)[0], [0.0, -1.2, 1.6, -1.97, -1.57, 0.0], atol=1e-9)


def test_task_line_on_panda_holds_orientation(panda_line):
    import pinocchio as pin

    p = panda_line
    assert p.max_task_error() < 1e-5
    fd_check(p, np.random.default_rng(2).uniform(0.01, 0.99, 60), tol=1e-5)
    pm, data, fid = p._pin
    out = np.zeros((3, 7))
    for x in np.linspace(0, 1, 11):
        q = p.evaluate(float(x), out)[0]
        pin.framesForwardKinematics(pm, data, q)
        np.testing.assert_allclose(data.oMf[fid].rotation, p.start_pose.rotation, atol=1e-5)


def test_unreachable_target_is_an_error():
    with pytest.raises(IKError):
        TaskLine(P2R, [-0.8, 1.2], displacement=[0.6, 0.0, 0.3], orientation="free")


def test_task_path_bad_arguments():
    with pytest.raises(ValueError, match="frame"):
        TaskLine(P2R, [-0.8, 1.2], displacement=[0.1, 0, 0], frame="nope", orientation="free")
    with pytest.raises(ValueError, match="q_start"):
        TaskLine(P2R, [-0.8], displacement=[0.1, 0, 0], orientation="free")
    with pytest.raises(ValueError, match="orientation"):
        TaskLine(P2R, [-0.8, 1.2], displacement=[0.1, 0, 0], orientation="sideways")
