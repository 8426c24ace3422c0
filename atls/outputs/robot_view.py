"""The robot in 3D for the recording: one entity per MuJoCo body, its geoms, its poses over time.

MuJoCo quaternions are (w, x, y, z); Rerun wants (x, y, z, w).  A robot loaded from a
URDF, or a model that names its source URDF, gets the URDF's meshes (found in the
installed package) for drawing.
"""

from __future__ import annotations

import mujoco
import numpy as np
import rerun as rr

from atls.sim.arms import URDF_TEXT, add_visual_meshes
from atls.sim.urdf_robot import visual_model as urdf_visual_model

__all__ = ["body_entities", "log_robot_geometry", "body_poses", "moving_bodies", "tool_site", "site_positions",
           "visual_model"]


def _wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def _name(m: mujoco.MjModel, obj: mujoco.mjtObj, i: int, fallback: str) -> str:
    n = mujoco.mj_id2name(m, obj, i)
    if not n:
        return fallback
    return "".join(c if c.isalnum() or c in "_-." else "_" for c in n)


def body_entities(m: mujoco.MjModel) -> list[str]:
    """One entity name per body (world is ``world``); unique even with duplicate names."""
    out, seen = [], set()
    for b in range(m.nbody):
        name = "world" if b == 0 else _name(m, mujoco.mjtObj.mjOBJ_BODY, b, f"body{b}")
        if name in seen:
            name = f"{name}_{b}"
        seen.add(name)
        out.append(name)
    return out


def _geom_archetype(m: mujoco.MjModel, g: int):
    """The Rerun archetype of geom ``g`` in its own frame, or ``None`` (planes, height fields...)."""
    gt = mujoco.mjtGeom
    kind = int(m.geom_type[g])
    size = np.asarray(m.geom_size[g], dtype=float)
    matid = int(m.geom_matid[g])
    rgba = np.asarray(m.mat_rgba[matid] if matid >= 0 else m.geom_rgba[g], dtype=float)
    color = [int(round(255 * float(np.clip(c, 0.0, 1.0)))) for c in rgba]
    if kind == gt.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=[color], fill_mode="solid")
    if kind == gt.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[color], fill_mode="solid")
    if kind == gt.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=[color], fill_mode="solid")
    if kind == gt.mjGEOM_CAPSULE:
        # Rerun's capsule runs from the origin along +z; MuJoCo's is centred.
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[[0.0, 0.0, -size[1]]],
                             colors=[color])
    if kind == gt.mjGEOM_CYLINDER:
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[color], fill_mode="solid")
    if kind == gt.mjGEOM_MESH:
        mid = int(m.geom_dataid[g])
        if mid < 0 or m.nmeshvert == 0:
            return None
        v0, nv = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
        f0, nf = int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
        if nv == 0 or nf == 0:
            return None
        verts = np.asarray(m.mesh_vert[v0 : v0 + nv], dtype=np.float32)
        faces = np.asarray(m.mesh_face[f0 : f0 + nf], dtype=np.uint32)
        return rr.Mesh3D(vertex_positions=verts, triangle_indices=faces, albedo_factor=color)
    return None  # plane, height field, SDF


def _log_links(rec: rr.RecordingStream, root: str, m: mujoco.MjModel, bodies: list[str]) -> None:
    """A stick figure for a model with nothing to draw on its moving bodies (a URDF whose meshes
    MuJoCo cannot decode): a segment from each body to each of its children."""
    for b in range(1, m.nbody):
        if np.linalg.norm(m.body_pos[b]) > 1e-9:
            rec.log(f"{root}/{bodies[int(m.body_parentid[b])]}/link_to_{bodies[b]}",
                    rr.LineStrips3D([[[0.0, 0.0, 0.0], m.body_pos[b].tolist()]], radii=[0.015],
                                    colors=[[180, 180, 190]]), static=True)


def log_robot_geometry(rec: rr.RecordingStream, root: str, m: mujoco.MjModel, bodies: list[str]) -> None:
    """Each geom under its body's entity, static (a stick figure where no moving body has one)."""
    rec.log(root, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    taken: set[str] = set()
    moving = set(moving_bodies(m))
    drawn_moving = False
    for g in range(m.ngeom):
        arch = _geom_archetype(m, g)
        if arch is None:
            continue
        b = int(m.geom_bodyid[g])
        drawn_moving = drawn_moving or b in moving
        name = _name(m, mujoco.mjtObj.mjOBJ_GEOM, g, f"geom{g}")
        path = f"{root}/{bodies[b]}/{name}"
        if path in taken:
            path = f"{path}_{g}"
        taken.add(path)
        rec.log(path, rr.Transform3D(translation=m.geom_pos[g], quaternion=_wxyz_to_xyzw(m.geom_quat[g])),
                static=True)
        rec.log(path, arch, static=True)
    if not drawn_moving:
        _log_links(rec, root, m, bodies)


def body_poses(m: mujoco.MjModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World positions ``(N, nbody, 3)`` and xyzw quaternions ``(N, nbody, 4)`` for joint rows ``q``."""
    d = mujoco.MjData(m)
    N = q.shape[0]
    pos = np.empty((N, m.nbody, 3))
    quat = np.empty((N, m.nbody, 4))
    nq = min(m.nq, q.shape[1])
    for k in range(N):
        d.qpos[:nq] = q[k, :nq]
        mujoco.mj_kinematics(m, d)
        pos[k] = d.xpos
        quat[k] = d.xquat
    return pos, _wxyz_to_xyzw(quat)


def moving_bodies(m: mujoco.MjModel) -> list[int]:
    """Bodies whose pose can change: those with a joint, or below one (not welded to the world)."""
    return [b for b in range(1, m.nbody) if int(m.body_weldid[b]) != 0]


def tool_site(m: mujoco.MjModel) -> int | None:
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool")
    return None if sid < 0 else sid


def site_positions(m: mujoco.MjModel, site: int, q: np.ndarray) -> np.ndarray:
    d = mujoco.MjData(m)
    out = np.empty((q.shape[0], 3))
    for k in range(q.shape[0]):
        d.qpos[: q.shape[1]] = q[k]
        mujoco.mj_kinematics(m, d)
        out[k] = d.site_xpos[site]
    return out


def visual_model(setup) -> mujoco.MjModel:
    """The model drawn in 3D (``setup.robot``'s): a robot loaded from a URDF is its URDF again with
    the meshes (found in the installed package or beside the URDF; the same bodies and joints as
    the plant); a model generated from example-robot-data gets the URDF's meshes added; any other
    model is drawn as it is.  Where the meshes cannot be found, the plant's model is drawn."""
    robot = setup.robot
    m = robot.mj_model
    source = getattr(robot, "urdf", None)
    if source is not None:
        try:
            return urdf_visual_model(source.path, source.fixed_joints, source.tool_frame)
        except (OSError, ValueError):
            return m
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_TEXT, i) for i in range(m.ntext)]
    if URDF_TEXT not in names:
        return m
    spec = mujoco.MjSpec.from_file(str(robot.model_path))
    try:
        add_visual_meshes(spec)
    except (OSError, ValueError):
        return m  # the package's meshes are not to be found: primitives only
    return spec.compile()
