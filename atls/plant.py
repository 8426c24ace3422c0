"""The plant: MuJoCo steps the robot; joint velocities saturate, eq. (7).

Velocity saturation is a saturated integrator: after every physics step each
joint velocity is clipped into ``[qdot_min_i, qdot_max_i]``.  The control
callback is installed for the first physics step of each control period only:
it would hold its output on every other call anyway, and an installed Python
callback costs about a microsecond per call (four calls per RK4 step).  It is
always uninstalled on exit, also on error, so no global survives a run.
"""

from __future__ import annotations

import mujoco
import numpy as np

from atls.robots import Robot

__all__ = ["Plant", "actuator_map", "CLIP_TOL"]

CLIP_TOL = 1e-9
"""A clip counts as velocity saturation when it exceeds this fraction of the bound."""


def actuator_map(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """For each actuator, the joint it drives and its gear; every joint needs exactly one motor."""
    joints = np.full(model.nu, -1, dtype=int)
    gears = np.ones(model.nu)
    for a in range(model.nu):
        if model.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
            raise ValueError(f"actuator {a} does not drive a joint")
        joints[a] = model.actuator_trnid[a, 0]
        gears[a] = model.actuator_gear[a, 0]
    if sorted(joints.tolist()) != list(range(model.njnt)):
        raise ValueError("the model needs exactly one motor per joint")
    return joints, gears


class Plant:
    """MuJoCo model and data of one robot, with velocity saturation (7)."""

    def __init__(self, robot: Robot, saturate_velocity: bool = True) -> None:
        self.model = robot.mj_model
        self.data = mujoco.MjData(self.model)
        self.qdot_min = robot.limits.qdot_min.tolist()
        self.qdot_max = robot.limits.qdot_max.tolist()
        self.saturate_velocity = saturate_velocity
        self.h = float(self.model.opt.timestep)
        self.actuator_joint, self.actuator_gear = actuator_map(self.model)
        self.clip_max = 0.0

    def reset(self, q0: np.ndarray, qdot0: np.ndarray | None = None) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q0
        self.data.qvel[:] = 0.0 if qdot0 is None else qdot0
        mujoco.mj_forward(self.model, self.data)

    def run(self, callback, n_samples: int, substeps: int, clipped: np.ndarray) -> None:
        """``n_samples`` control periods of ``substeps`` physics steps each.

        ``clipped[k]`` receives the number of steps of period k after which a
        joint velocity was saturated by more than ``CLIP_TOL`` (relative to its
        bound: a velocity riding its bound to rounding is clipped but not
        counted); ``clip_max`` the largest amount clipped.
        """
        m, d = self.model, self.data
        qvel = d.qvel
        lo, hi = self.qdot_min, self.qdot_max
        joints = range(len(lo))
        step = mujoco.mj_step
        install = mujoco.set_mjcb_control
        saturate = self.saturate_velocity
        tol = [CLIP_TOL * max(h, -lo_j) for h, lo_j in zip(hi, lo)]
        worst = 0.0
        try:
            for k in range(n_samples):
                install(callback)
                count = 0
                for s in range(substeps):
                    step(m, d)
                    if s == 0:
                        install(None)
                    if saturate:
                        hit = False
                        for j in joints:
                            v = qvel[j]
                            if v > hi[j]:
                                qvel[j] = hi[j]
                                over = v - hi[j]
                            elif v < lo[j]:
                                qvel[j] = lo[j]
                                over = lo[j] - v
                            else:
                                continue
                            if over > worst:
                                worst = over
                            if over > tol[j]:
                                hit = True
                        if hit:
                            count += 1
                clipped[k] = count
        finally:
            install(None)
            self.clip_max = worst
