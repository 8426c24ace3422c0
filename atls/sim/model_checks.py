"""The checks every robot model passes at load: plain torque motors, and both simulators agreeing.

* :func:`check_torque_motors`: the controller writes joint torques (8), so each
  actuator must be a plain torque motor on a hinge or slide joint: transmission
  joint, fixed gain 1 (any non-zero gear: the plant divides by it), no bias (a
  position or velocity servo has one), no activation dynamics, no actuator
  damping or armature, no plugin; and exactly one per joint.  Published MuJoCo
  models mostly use position servos: they pass every other check and give
  nonsense, so they are refused with one line naming the actuator.
* :func:`check_consistency`: MuJoCo (the plant) and Pinocchio (the KBE and the
  controller) must see the same dynamics.  At a few random states it compares
  MuJoCo's ``mj_fullM`` and ``qfrc_bias`` with Pinocchio's ``crba`` and
  ``rnea(q, v, 0)`` (armature on both diagonals, joint damping in neither: the
  KBE takes viscous friction from MuJoCo's ``dof_damping``), and MuJoCo's
  ``tool`` site with Pinocchio's ``tool`` frame where both exist.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import mujoco
import numpy as np
import pinocchio as pin

__all__ = ["ActuatorError", "ModelMismatchError", "Consistency", "check_torque_motors", "check_consistency",
           "RTOL", "TOOL_ATOL", "STATES", "TOOL"]

RTOL = 1e-9
"""Largest relative difference of mass matrix or bias terms accepted.  The example-robot-data arms
and the built-in models agree to about 1e-15: this leaves room for rounding in large models and
still catches any modelling difference (a mass off by 1e-6 of itself, a missed armature)."""

TOOL_ATOL = 1e-9
"""Largest distance (m) accepted between MuJoCo's ``tool`` site and Pinocchio's ``tool`` frame."""

STATES = 5
"""Random states compared at load."""

TOOL = "tool"
"""The name of the tool site (MuJoCo) and frame (Pinocchio)."""

_HINT = "atls needs one plain torque motor per joint (<motor joint=...>: gain 1, no bias, no dynamics)"


class ActuatorError(ValueError):
    """An actuator that is not a plain torque motor on a joint (the message names it)."""


class ModelMismatchError(ValueError):
    """MuJoCo's and Pinocchio's models of the same robot disagree."""


def _name(m: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(m, obj, i) or f"#{i}"


def _servo_kind(m: mujoco.MjModel, a: int) -> str:
    """What an actuator with an affine bias is (``biasprm = [b0, -kp, -kv]``)."""
    bp = m.actuator_biasprm[a]
    if m.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_INTEGRATOR:
        kind = "integrated-velocity servo"
    else:
        kind = "position servo" if bp[1] != 0 else "velocity servo" if bp[2] != 0 else "affine bias"
    gains = ", ".join(f"{k} {-v:g}" for k, v in (("kp", bp[1]), ("kv", bp[2])) if v != 0)
    return f"{kind} (bias affine{': ' + gains if gains else ''})"


def _actuator_problem(m: mujoco.MjModel, a: int) -> str | None:
    """Why actuator ``a`` is not a plain torque motor on a hinge or slide joint (``None``: it is)."""
    trn = mujoco.mjtTrn(int(m.actuator_trntype[a]))
    if trn != mujoco.mjtTrn.mjTRN_JOINT:
        return f"transmission {trn.name[len('mjTRN_'):].lower()}, not a joint"
    j = int(m.actuator_trnid[a, 0])
    jtype = mujoco.mjtJoint(int(m.jnt_type[j]))
    if jtype not in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
        return f"drives the {jtype.name[len('mjJNT_'):].lower()} joint {_name(m, mujoco.mjtObj.mjOBJ_JOINT, j)!r}"
    bias = mujoco.mjtBias(int(m.actuator_biastype[a]))
    if bias == mujoco.mjtBias.mjBIAS_AFFINE:
        return _servo_kind(m, a)
    if bias != mujoco.mjtBias.mjBIAS_NONE:
        return f"bias {bias.name[len('mjBIAS_'):].lower()}"
    dyn = mujoco.mjtDyn(int(m.actuator_dyntype[a]))
    if dyn != mujoco.mjtDyn.mjDYN_NONE:
        return f"activation dynamics {dyn.name[len('mjDYN_'):].lower()}"
    gain = mujoco.mjtGain(int(m.actuator_gaintype[a]))
    if gain != mujoco.mjtGain.mjGAIN_FIXED:
        return f"gain {gain.name[len('mjGAIN_'):].lower()}, not fixed"
    if m.actuator_gainprm[a, 0] != 1.0:
        return f"gain {m.actuator_gainprm[a, 0]:g}, not 1 (the gear scales the torque, the gain must be 1)"
    if m.actuator_gear[a, 0] == 0.0:
        return "gear 0"
    for attr, what in (("actuator_damping", "damping"), ("actuator_armature", "armature")):
        values = getattr(m, attr, None)
        if values is not None and np.any(np.asarray(values[a]) != 0):
            return f"actuator {what} {np.asarray(values[a]).ravel().tolist()}"
    if m.actuator_plugin[a] >= 0:
        return "a plugin actuator"
    return None


def check_torque_motors(m: mujoco.MjModel) -> None:
    """Refuse, with one line naming the (first) actuator, a model whose actuators are not plain
    torque motors on hinge or slide joints, or that has not exactly one motor per joint."""
    bad = []
    for a in range(m.nu):
        why = _actuator_problem(m, a)
        if why:
            bad.append(f"actuator {_name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a)!r}: {why}")
    if bad:
        more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
        raise ActuatorError(f"{bad[0]}{more}; {_HINT}")
    count = np.bincount(np.asarray(m.actuator_trnid[:, 0], dtype=int), minlength=m.njnt) if m.nu else \
        np.zeros(m.njnt, dtype=int)
    for j in range(m.njnt):
        if count[j] != 1:
            raise ActuatorError(f"joint {_name(m, mujoco.mjtObj.mjOBJ_JOINT, j)!r} has {count[j]} motors; {_HINT}")


@dataclass(frozen=True)
class Consistency:
    """MuJoCo against Pinocchio at ``states`` random states (what :func:`check_consistency` found)."""

    states: int
    mass_rel: float
    """Largest ``max|H_mj - H_pin| / max|H_pin|``."""
    bias_rel: float
    """Largest ``max|b_mj - b_pin| / scale``, ``b = c(q, v) + g(q)``, ``scale`` the largest of
    ``max|b_pin|``, ``max|b_mj|`` and ``max|H_pin| * 1 s^-2`` (a robot without bias forces
    compares its rounding with its inertia, not with zero)."""
    tool_abs: float | None = None
    """Largest distance (m) between MuJoCo's ``tool`` site and Pinocchio's ``tool`` frame;
    ``None`` where the model has none."""

    @property
    def rel(self) -> float:
        """The largest relative difference (mass matrix or bias terms)."""
        return max(self.mass_rel, self.bias_rel)

    def as_dict(self) -> dict[str, float | int | None]:
        return {**asdict(self), "rel": self.rel}


def _states(m: mujoco.MjModel, velocity: np.ndarray | None, states: int, seed: int):
    """``states`` random ``(q, v)``: q uniform in the joint ranges (+-pi rad or +-1 m where
    unbounded), v uniform within ``velocity`` (+-1 where it is not finite)."""
    limited = np.asarray(m.jnt_limited, dtype=bool)
    slide = np.asarray(m.jnt_type) == mujoco.mjtJoint.mjJNT_SLIDE
    span = np.where(slide, 1.0, math.pi)
    lo = np.where(limited, m.jnt_range[:, 0], -span)
    hi = np.where(limited, m.jnt_range[:, 1], span)
    v = np.ones(m.nv) if velocity is None else np.asarray(velocity, dtype=float)
    v = np.where(np.isfinite(v) & (v > 0), v, 1.0)
    rng = np.random.default_rng(seed)
    return [(rng.uniform(lo, hi), rng.uniform(-v, v)) for _ in range(states)]


def _tool_ids(m: mujoco.MjModel, pm: pin.Model) -> tuple[int, int] | None:
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, TOOL)
    if site < 0 or not pm.existFrame(TOOL):
        return None
    return site, pm.getFrameId(TOOL)


def _check_joints(m: mujoco.MjModel, pm: pin.Model) -> None:
    names = tuple(_name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt))
    pnames = tuple(pm.names[1:])
    if names != pnames:
        raise ModelMismatchError(f"MuJoCo's joints {names} and Pinocchio's {pnames} differ")
    if m.nq != m.nv or pm.nq != pm.nv or m.nv != pm.nv:
        raise ModelMismatchError(f"only 1-DoF joints (hinge, slide) are supported: MuJoCo nq={m.nq} nv={m.nv}, "
                                 f"Pinocchio nq={pm.nq} nv={pm.nv}")


def _compare(m: mujoco.MjModel, pm: pin.Model, velocity, states: int, seed: int) -> Consistency:
    n = m.nv
    d, pd = mujoco.MjData(m), pm.createData()
    H = np.zeros((n, n))
    tool = _tool_ids(m, pm)
    worst_h = worst_b = 0.0
    worst_tool = 0.0 if tool else None
    for q, v in _states(m, velocity, states, seed):
        d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, H)
        Hp = pin.crba(pm, pd, q)
        Hp = np.triu(Hp) + np.triu(Hp, 1).T
        bp = pin.rnea(pm, pd, q, v, np.zeros(n))
        h_scale = float(np.abs(Hp).max())
        worst_h = max(worst_h, float(np.abs(H - Hp).max()) / h_scale)
        b_scale = max(float(np.abs(bp).max()), float(np.abs(d.qfrc_bias).max()), h_scale)
        worst_b = max(worst_b, float(np.abs(d.qfrc_bias - bp).max()) / b_scale)
        if tool:
            pin.framesForwardKinematics(pm, pd, q)
            gap = float(np.linalg.norm(d.site_xpos[tool[0]] - pd.oMf[tool[1]].translation))
            worst_tool = max(worst_tool, gap)
    return Consistency(states, worst_h, worst_b, worst_tool)


def check_consistency(m: mujoco.MjModel, pm: pin.Model, *, velocity: np.ndarray | None = None,
                      states: int = STATES, seed: int = 0, rtol: float = RTOL,
                      raise_error: bool = True) -> Consistency:
    """Compare both simulators at ``states`` random states (see the module text).

    Different joints, or (with ``raise_error``) a relative difference beyond ``rtol`` or a
    tool gap beyond :data:`TOOL_ATOL`, raise :class:`ModelMismatchError`; NaN counts as beyond.
    """
    _check_joints(m, pm)
    c = _compare(m, pm, velocity, states, seed)
    if raise_error:
        if not c.rel <= rtol:
            raise ModelMismatchError(f"MuJoCo and Pinocchio disagree: mass matrix {c.mass_rel:.3g}, bias terms "
                                     f"{c.bias_rel:.3g} relative at {states} random states (tolerance {rtol:g})")
        if c.tool_abs is not None and not c.tool_abs <= TOOL_ATOL:
            raise ModelMismatchError(f"MuJoCo's tool site and Pinocchio's tool frame are {c.tool_abs:.3g} m apart")
    return c
