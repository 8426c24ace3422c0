"""A URDF arm as the two models atls needs: MuJoCo's spec (the plant) and Pinocchio's model (the KBE).

Both are read from the same welded URDF text (:func:`atls.sim.urdf.weld`), so they
agree by construction; :func:`atls.sim.robots.load_robot` checks that they do.

The plant (:func:`build`): MuJoCo's URDF reader, then

* one plain torque motor per moving joint (transmission joint, gain 1, gear 1,
  no bias), ``ctrlrange`` = ``forcerange`` = the joint's ``actuatorfrcrange`` =
  +- its effort limit (the URDF's, or the user's where it has none);
* the velocity limits (which MuJoCo's reader drops) returned by joint name;
* joint damping kept (viscous friction ``F`` of eq. (5)); Coulomb friction
  (``<dynamics friction>``, MuJoCo's ``frictionloss``) dropped, since the KBE has
  none (a note says so);
* no geometry at all: inertia comes from the ``<inertial>`` elements only
  (``inertiafromgeom`` false, as Pinocchio has it), so the plant is machine
  independent and nothing collides; :func:`visual_model` adds the meshes back
  for drawing;
* a ``tool`` site at the tool frame (added before the first compile: MuJoCo
  fuses static bodies into their parents in the spec itself, and the site
  moves with its link);
* RK4 at 1e-4 s, as the built-in models (``[plant]`` may change both).

The KBE model (:func:`pinocchio_model`): Pinocchio's URDF reader on the same
text with ``continuous`` joints as unbounded ``revolute`` ones (``nq = nv``),
and a ``tool`` frame at the tool frame (the default frame of task-space paths).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from atls.sim import urdf
from atls.sim.model_checks import TOOL
from atls.sim.urdf import Overrides, UrdfError

__all__ = ["UrdfModels", "build", "pinocchio_model", "mesh_spec", "visual_model", "TIMESTEP", "INTEGRATOR"]

TIMESTEP = 1e-4
INTEGRATOR = mujoco.mjtIntegrator.mjINT_RK4

_MESH_DECODE_ERROR = "no decoder found for mesh file"


@dataclass
class UrdfModels:
    """What :func:`build` makes of a URDF: the plant's spec (not compiled), the KBE model,
    the velocity bounds by joint name, and notes on what was changed or dropped."""

    spec: mujoco.MjSpec
    pin_model: pin.Model
    velocity: dict[str, float]
    notes: list[str] = field(default_factory=list)


def _spec(path: Path, text: str, tool_frame: str | None) -> mujoco.MjSpec:
    """MuJoCo's spec of the welded text: inertia from ``<inertial>`` only, the ``tool`` site."""
    spec = mujoco.MjSpec.from_string(text)
    spec.modelname = spec.modelname or path.stem
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.option.timestep = TIMESTEP
    spec.option.integrator = INTEGRATOR
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    if tool_frame:
        body = spec.body(tool_frame)
        if body is None:
            links = ", ".join(b.name for b in spec.bodies if b.name and b.name != "world")
            raise UrdfError("tool_frame", f"{path}: no link {tool_frame!r}; its links: {links}")
        body.add_site(name=TOOL)
    return spec


def _strip_geometry(spec: mujoco.MjSpec) -> None:
    for g in list(spec.geoms):
        spec.delete(g)
    for m in list(spec.meshes):
        spec.delete(m)


def _add_motors(spec: mujoco.MjSpec, path: Path, joints: urdf.UrdfJoints, effort: np.ndarray) -> list[str]:
    """One torque motor per moving joint, +- its effort; Coulomb friction dropped (the notes say)."""
    by_name = {j.name: j for j in spec.joints}
    if sorted(by_name) != sorted(joints.names):
        raise UrdfError("model", f"{path}: MuJoCo's joints {sorted(by_name)} are not the URDF's "
                        f"moving joints {sorted(joints.names)}")
    dropped = []
    for name, e in zip(joints.names, effort):
        j = by_name[name]
        if j.frictionloss != 0:
            dropped.append(f"{name} {j.frictionloss:g}")
            j.frictionloss = 0.0
        j.actfrclimited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.actfrcrange = [-e, e]
        spec.add_actuator(name=f"{name}_motor", trntype=mujoco.mjtTrn.mjTRN_JOINT, target=name,
                          ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE, ctrlrange=[-e, e],
                          forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE, forcerange=[-e, e])
    if dropped:
        return [f"Coulomb friction (<dynamics friction>) dropped, the KBE has none: {', '.join(dropped)}"]
    return []


def _weld_notes(path: Path, fixed_joints: Sequence[str]) -> list[str]:
    """A note for each joint welded at 0 outside its own range."""
    welded = urdf.read_joints(urdf.parse(path))  # the joints before welding
    notes = []
    for name in fixed_joints:
        if name in welded.names:
            i = welded.names.index(name)
            lo, hi = welded.lower[i], welded.upper[i]
            if not lo <= 0.0 <= hi:
                notes.append(f"{name} welded at 0, outside its range [{lo:g}, {hi:g}]")
    return notes


def _equal_limit_notes(path: Path, fixed_joints: Sequence[str]) -> list[str]:
    """A note naming the moving joints whose equal lower and upper bounds :func:`atls.sim.urdf.weld` dropped."""
    names = [n for n in urdf.equal_limits(urdf.parse(path)) if n not in fixed_joints]
    return [f"equal lower and upper position bounds taken as none, as MuJoCo takes them: {', '.join(names)}"] \
        if names else []


def pinocchio_model(path: str | Path, fixed_joints: Sequence[str] = (), tool_frame: str | None = None,
                    text: str | None = None) -> pin.Model:
    """Pinocchio's model of the welded URDF (``text`` when given, else welded here): continuous
    joints as unbounded revolute ones (and any joint whose ``<limit>`` gives no bounds unbounded,
    as MuJoCo has it), a ``tool`` frame at ``tool_frame``; gravity -9.81 z."""
    path = Path(path)
    text = urdf.weld(path, fixed_joints) if text is None else text
    pm = pin.buildModelFromXML(urdf.as_revolute(text))
    unbounded = set(urdf.read_joints(text).unbounded())  # as MuJoCo has them
    lo, hi = pm.lowerPositionLimit.copy(), pm.upperPositionLimit.copy()
    for i in range(1, pm.njoints):
        if pm.names[i] in unbounded:
            lo[pm.joints[i].idx_q], hi[pm.joints[i].idx_q] = -np.inf, np.inf
    pm.lowerPositionLimit, pm.upperPositionLimit = lo, hi
    if tool_frame:
        _add_tool_frame(pm, path, tool_frame)
    return pm


def _add_tool_frame(pm: pin.Model, path: Path, tool_frame: str) -> None:
    if not pm.existFrame(tool_frame, pin.FrameType.BODY):
        raise UrdfError("tool_frame", f"{path}: no link {tool_frame!r}")
    fid = pm.getFrameId(tool_frame, pin.FrameType.BODY)  # a joint may have the link's name (so100)
    if pm.existFrame(TOOL):
        if tool_frame != TOOL:
            raise UrdfError("tool_frame", f"{path}: has a frame named {TOOL!r} already; name it as the tool frame")
        return
    f = pm.frames[fid]
    pm.addFrame(pin.Frame(TOOL, f.parentJoint, fid, f.placement, pin.FrameType.OP_FRAME))


def build(path: str | Path, *, fixed_joints: Sequence[str] = (), tool_frame: str | None = None,
          effort: Overrides = None, velocity: Overrides = None) -> UrdfModels:
    """The plant's spec and the KBE model of a URDF (see the module text).

    ``fixed_joints`` are welded at 0; ``effort`` / ``velocity`` replace the URDF's limits (a
    mapping joint name -> value, one value per moving joint, or one value).  A problem the user
    can fix is a :class:`~atls.sim.urdf.UrdfError` whose ``key`` names the ``[robot]`` key.
    """
    path = Path(path)
    text = urdf.weld(path, fixed_joints)
    joints = urdf.read_joints(text)
    if not joints.names:
        raise UrdfError("model", f"{path}: no moving joint")
    eff, vel = urdf.joint_limits(path, joints, effort, velocity)
    spec = _spec(path, text, tool_frame)
    _strip_geometry(spec)
    notes = (_weld_notes(path, fixed_joints) + _add_motors(spec, path, joints, eff)
             + _equal_limit_notes(path, fixed_joints))
    if joints.continuous():
        notes.append(f"continuous joints {', '.join(joints.continuous())}: unbounded hinges")
    pm = pinocchio_model(path, fixed_joints, tool_frame, text=text)
    return UrdfModels(spec, pm, dict(zip(joints.names, vel.tolist())), notes)


def _drop_undecodable_meshes(spec: mujoco.MjSpec) -> list[str]:
    """Delete the meshes (and their geoms) of a format MuJoCo cannot decode (Collada ``.dae``);
    they carry no mass.  Returns the file suffixes dropped; other compile errors propagate."""
    dropped: list[str] = []
    for _ in range(8):
        try:
            spec.compile()
            return dropped
        except ValueError as exc:
            if _MESH_DECODE_ERROR not in str(exc):
                raise
            suffix = Path(str(exc).split("'")[1]).suffix.lower()
            dropped.append(suffix)
            bad = {m.name for m in spec.meshes if Path(m.file).suffix.lower() == suffix}
            for g in list(spec.geoms):
                if g.type == mujoco.mjtGeom.mjGEOM_MESH and g.meshname in bad:
                    spec.delete(g)
            for m in list(spec.meshes):
                if m.name in bad:
                    spec.delete(m)
    return dropped


def mesh_spec(path: str | Path, fixed_joints: Sequence[str] = (), tool_frame: str | None = None) -> mujoco.MjSpec:
    """MuJoCo's spec of the welded URDF with its (collision) meshes, found in the installed
    package or beside the URDF; meshes MuJoCo cannot decode are dropped.  For drawing: the
    bodies and joints are the plant's, the geoms collide with nothing and weigh nothing."""
    path = Path(path)
    spec = _spec(path, urdf.weld(path, fixed_joints), tool_frame)
    spec.compiler.discardvisual = False  # else compile() deletes the geoms that collide with nothing
    for m in spec.meshes:
        m.file = urdf.mesh_file(m.file, path)
    for g in spec.geoms:
        g.contype, g.conaffinity = 0, 0
    _drop_undecodable_meshes(spec)
    return spec


def visual_model(path: str | Path, fixed_joints: Sequence[str] = (), tool_frame: str | None = None) -> mujoco.MjModel:
    """The compiled :func:`mesh_spec`: the robot as the recording draws it."""
    return mesh_spec(path, fixed_joints, tool_frame).compile()
