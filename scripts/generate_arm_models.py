#!/usr/bin/env python
"""Generate models/ur5.xml and models/panda.xml from example-robot-data's URDFs.

The URDF installed with the ``example-robot-data`` package (found from the
installed distribution, never a fixed path; the URDF, welded joints and tool
frame are those of the aliases ``example-robot-data:ur5`` / ``:panda``, see
``atls.sim.robot_data.ALIASES``) is loaded by MuJoCo's URDF reader
(which fuses fixed joints and their links' inertia into the parent body).  The
compiled model is then written out element by element, every number in
round-trip precision (``repr``), so the file reproduces MuJoCo's compiled
model exactly and Pinocchio's mass matrix from the URDF to rounding (~1e-15).

What the generated file adds or leaves out:

* one ``<motor>`` per joint; ``ctrlrange`` = ``forcerange`` = the URDF effort;
* the URDF velocity limits as ``<custom><numeric name="atls_velocity_limit">``;
* the real arm's interface limits where the alias declares them (Panda: Franka's), one
  ``<custom><numeric>`` per limit (``atls.sim.robots.INTERFACE_NUMERICS``) and their source as
  ``<custom><text name="atls_interface_source">``; MuJoCo's physics ignores numerics;
* gravity -9.81 z, RK4 at 1e-4 s (as the Cartesian model), contacts disabled
  (the arm moves in free space; mesh contacts would cost about 4x per step);
* Panda's finger joints welded (the 7 arm joints only);
* no meshes (``atls.sim.arms.add_visual_meshes`` adds the installed ones at load
  time), only thin massless capsules between the joints, so the file is
  machine independent; the source URDF is named relative to the share folder;
* a ``tool`` site at the URDF's tool frame (UR5 ``tool0``, Panda ``panda_hand_tcp``);
* ``<compiler angle="radian" inertiafromgeom="false">``: no frames, every
  ``<inertial>`` with ``diaginertia`` (what Pinocchio's MJCF reader needs).

Usage: ``python scripts/generate_arm_models.py [--out-dir models] [ur5 panda]``.
Running it again gives byte-identical files.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import sys
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from atls.sim import urdf
from atls.sim.arms import ARMS, FIXED_JOINTS_TEXT, TOOL_SITE, URDF_TEXT, urdf_path
from atls.sim.robots import INTERFACE_NUMERICS, INTERFACE_SOURCE_TEXT, VELOCITY_LIMIT_NUMERIC
from atls.sim.urdf_robot import pinocchio_model

REPO = Path(__file__).resolve().parents[1]
TIMESTEP = "1e-4"
INTEGRATOR = "RK4"
GRAVITY = (0.0, 0.0, -9.81)
CAPSULE_RADIUS = 0.03


def fmt(x: float) -> str:
    """A float in the shortest text that reads back to the same double."""
    x = float(x)
    if x == 0.0:
        return "0"
    if x.is_integer() and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


def vec(values) -> str:
    return " ".join(fmt(v) for v in values)


def welded_urdf(name: str) -> str:
    """The arm's URDF text with its joints welded (what both libraries read)."""
    return urdf.weld(urdf_path(name), ARMS[name].fixed_joints)


def compiled_urdf(name: str) -> mujoco.MjModel:
    """MuJoCo's model of the URDF (fixed joints welded), without geoms and meshes."""
    spec = mujoco.MjSpec.from_string(welded_urdf(name))
    for g in list(spec.geoms):
        spec.delete(g)
    for m in list(spec.meshes):
        spec.delete(m)
    return spec.compile()


def tool_site(name: str, m: mujoco.MjModel) -> tuple[int, np.ndarray, np.ndarray]:
    """Body id, position and wxyz quaternion of the tool frame, from Pinocchio's URDF model."""
    model = pinocchio_model(urdf_path(name), ARMS[name].fixed_joints)
    fid = model.getFrameId(ARMS[name].tool_frame)
    frame = model.frames[fid]
    joint = model.names[frame.parentJoint]
    jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, joint)
    if jid < 0 or np.any(m.jnt_pos[jid] != 0):
        raise RuntimeError(f"{name}: the tool frame's joint {joint!r} is not at its body's origin")
    placement = frame.placement
    xyzw = pin.Quaternion(placement.rotation).coeffs()
    return int(m.jnt_bodyid[jid]), np.array(placement.translation), np.array([xyzw[3], *xyzw[:3]])


def interface_numerics(name: str, joints: tuple[str, ...]) -> dict[str, str]:
    """The arm's declared interface limits as numeric data, by numeric name, in the order of ``joints``."""
    declared = ARMS[name].interface
    if declared is None:
        return {}
    missing = [j for j in joints if j not in declared.joints]
    if missing:
        raise RuntimeError(f"{name}: the interface limits name no joint {', '.join(missing)}")
    out = {}
    for key, values in declared.declared().items():
        if key != "tool_speed_max":
            by_name = dict(zip(declared.joints, values))
            values = [by_name[j] for j in joints]
        out[INTERFACE_NUMERICS[key]] = vec(values) if isinstance(values, list) else fmt(values)
    return out


def mjcf(name: str) -> str:
    """The MJCF text of one arm."""
    src = ARMS[name]
    m = compiled_urdf(name)
    source = urdf.read_joints(welded_urdf(name))
    effort, velocity = urdf.joint_limits(urdf_path(name), source)
    joints = tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt))
    if joints != source.names:
        raise RuntimeError(f"{name}: MuJoCo joints {joints} are not the URDF's {source.names}")
    if np.any(m.dof_frictionloss != 0) or np.any(m.jnt_stiffness != 0) or np.any(m.dof_armature != 0):
        raise RuntimeError(f"{name}: joint friction, stiffness or armature is not supported by the KBE")
    if m.nq != m.nv or m.neq or m.ntendon:
        raise RuntimeError(f"{name}: only 1-DoF joints, no equality constraints or tendons")
    tool_body, tool_pos, tool_quat = tool_site(name, m)
    interface = interface_numerics(name, joints)
    dist = importlib.metadata.distribution("example-robot-data")

    children: dict[int, list[int]] = {b: [] for b in range(m.nbody)}
    for b in range(1, m.nbody):
        children[int(m.body_parentid[b])].append(b)

    out: list[str] = []
    w = out.append
    w("<!--")
    w(f"  {name}: generated by scripts/generate_arm_models.py; do not edit, run the script again.")
    w(f"  Source: {src.urdf} of example-robot-data {dist.version}")
    w("  (in the installed package's share folder), read by MuJoCo's URDF reader,")
    w("  fixed joints fused, every number written in full (round-trip) precision.")
    if src.fixed_joints:
        w(f"  Welded (fixed at 0): {', '.join(src.fixed_joints)}.")
    w("  Motors: ctrlrange = forcerange = the URDF effort limits; the URDF velocity")
    w(f"  limits are the custom numeric {VELOCITY_LIMIT_NUMERIC!r}; viscous friction is the")
    w("  URDF joint damping. No meshes: atls.sim.arms.add_visual_meshes adds the installed")
    w("  ones at load time; the capsules below are massless and collide with nothing.")
    if interface:
        w(f"  Interface limits of the real arm ({src.interface.source}): the numerics")
        w(f"  {', '.join(interface)} (MuJoCo's physics ignores them).")
    w("-->")
    w(f'<mujoco model="{name}">')
    w('  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>')
    w(f'  <option timestep="{TIMESTEP}" integrator="{INTEGRATOR}" gravity="{vec(GRAVITY)}">')
    w('    <flag contact="disable"/>')
    w("  </option>")
    w("  <custom>")
    w(f'    <numeric name="{VELOCITY_LIMIT_NUMERIC}" data="{vec(velocity)}"/>')
    for numeric, data in interface.items():
        w(f'    <numeric name="{numeric}" data="{data}"/>')
    if interface:
        w(f'    <text name="{INTERFACE_SOURCE_TEXT}" data="{src.interface.source}"/>')
    w(f'    <text name="{URDF_TEXT}" data="{src.urdf}"/>')
    if src.fixed_joints:
        w(f'    <text name="{FIXED_JOINTS_TEXT}" data="{" ".join(src.fixed_joints)}"/>')
    w("  </custom>")
    w("  <default>")
    w(f'    <geom type="capsule" size="{fmt(CAPSULE_RADIUS)}" contype="0" conaffinity="0" group="1" rgba="0.7 0.7 0.75 1"/>')
    w("  </default>")
    w("  <worldbody>")

    def capsules(body: int, indent: str) -> None:
        ends = [m.body_pos[c] for c in children[body]]
        if body == tool_body:
            ends.append(tool_pos)
        for end in ends:
            if np.linalg.norm(end) > 1e-9:
                w(f'{indent}<geom fromto="0 0 0 {vec(end)}"/>')

    def body_xml(b: int, indent: str) -> None:
        attrs = f'name="{mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)}"'
        if np.any(m.body_pos[b] != 0):
            attrs += f' pos="{vec(m.body_pos[b])}"'
        if np.any(m.body_quat[b] != (1, 0, 0, 0)):
            attrs += f' quat="{vec(m.body_quat[b])}"'
        w(f"{indent}<body {attrs}>")
        inner = indent + "  "
        iattrs = f'pos="{vec(m.body_ipos[b])}"'
        if np.any(m.body_iquat[b] != (1, 0, 0, 0)):
            iattrs += f' quat="{vec(m.body_iquat[b])}"'
        w(f'{inner}<inertial {iattrs} mass="{fmt(m.body_mass[b])}" diaginertia="{vec(m.body_inertia[b])}"/>')
        for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
            kind = {int(mujoco.mjtJoint.mjJNT_HINGE): "hinge", int(mujoco.mjtJoint.mjJNT_SLIDE): "slide"}[int(m.jnt_type[j])]
            jattrs = f'name="{joints[j]}" type="{kind}"'
            if np.any(m.jnt_pos[j] != 0):
                jattrs += f' pos="{vec(m.jnt_pos[j])}"'
            jattrs += f' axis="{vec(m.jnt_axis[j])}"'
            if m.jnt_limited[j]:
                jattrs += f' range="{vec(m.jnt_range[j])}"'
            dof = m.jnt_dofadr[j]
            if m.dof_damping[dof] != 0:
                jattrs += f' damping="{fmt(m.dof_damping[dof])}"'
            w(f"{inner}<joint {jattrs}/>")
        capsules(b, inner)
        if b == tool_body:
            w(f'{inner}<site name="{TOOL_SITE}" pos="{vec(tool_pos)}" quat="{vec(tool_quat)}"/>')
        for c in children[b]:
            body_xml(c, inner)
        w(f"{indent}</body>")

    capsules(0, "    ")
    for c in children[0]:
        body_xml(c, "    ")
    w("  </worldbody>")
    w("  <actuator>")
    for j, jname in enumerate(joints):
        e = fmt(effort[j])
        w(f'    <motor name="{jname}_motor" joint="{jname}" ctrlrange="-{e} {e}" forcerange="-{e} {e}"/>')
    w("  </actuator>")
    w("</mujoco>")
    return "\n".join(out) + "\n"


def generate(out_dir: Path, names=tuple(ARMS)) -> list[Path]:
    """Write ``<out_dir>/<name>.xml`` for each arm; returns the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in names:
        path = out_dir / f"{name}.xml"
        path.write_text(mjcf(name))
        paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", metavar="NAME", help=f"arms to write (default: {' '.join(ARMS)})")
    parser.add_argument("--out-dir", type=Path, default=REPO / "models")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in ARMS]
    if unknown:
        parser.error(f"unknown arm {unknown}; choose from {list(ARMS)}")
    for path in generate(args.out_dir, tuple(args.names) or tuple(ARMS)):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
