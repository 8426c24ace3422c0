"""Units of a robot's joint quantities and of its path parameter, for tables and figures."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco

__all__ = ["Units", "units_of"]


@dataclass(frozen=True)
class Units:
    """``q``, ``qdot``, ``tau``: joint position, velocity, torque; ``x``...: the path parameter."""

    q: str
    qdot: str
    tau: str
    x: str
    xdot: str
    xddot: str


def units_of(robot, path=None) -> Units:
    """Slides: m, m/s, N; hinges: rad, rad/s, N m (both: "m or rad" ...).  The path parameter's
    unit is the path's ``unit`` attribute (``rad`` for the ellipses), else ``1`` (dimensionless)."""
    m = robot.mj_model
    kinds = {int(m.jnt_type[j]) for j in range(m.njnt)}
    slide, hinge = int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE)
    if kinds == {slide}:
        q, qdot, tau = "m", "m/s", "N"
    elif kinds == {hinge}:
        q, qdot, tau = "rad", "rad/s", "N m"
    else:
        q, qdot, tau = "m or rad", "m/s or rad/s", "N or N m"
    x = getattr(path, "unit", "1") if path is not None else "1"
    per = "1/s" if x == "1" else f"{x}/s"
    per2 = "1/s²" if x == "1" else f"{x}/s²"
    return Units(q, qdot, tau, x, per, per2)
