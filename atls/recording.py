"""One Rerun recording (.rrd) of an experiment: every run's signals, its path and its robot.

``record_experiment(rrd_path, experiment_name, results, setup)`` writes all the
runs of one experiment into a single ``.rrd`` file, with a default blueprint
stored inside it (one tab per run), so that ``rerun file.rrd`` opens ready to read.

Entities, per run ``runs/<run name>/``:

* ``timelaw/x``      ``[x, r]``
* ``timelaw/xdot``   ``[xdot, xdot_max]`` (``[xdot]`` alone when the scaler has no bounds)
* ``timelaw/xddot``  ``[xddot, U_min, U_max]`` (U bounds clipped to a display range where
  they are infinite, see :func:`display_clip`; ``[xddot]`` alone without bounds)
* ``joints/tau/applied`` ``tau_i`` (the saturated command sent to the motors),
  ``joints/tau/command`` the unsaturated command (8), ``joints/tau/bounds`` the bounds (6)
  as two-row lines; ``joints/qdot/actual`` and ``joints/qdot/bounds`` likewise for (7)
* ``error``          ``||q_d - q||`` (true q)
* ``saturation``     0/1 series: torque command beyond its bound, joint velocity clipped,
  empty acceleration range
* ``metrics``        the run's metrics, a static markdown document
* ``plane/reference`` the path ``Gamma(x)`` in the plane (static line strip),
  ``plane/actual`` the travelled path (static line strip), ``plane/robot`` the point
  moving along it over time
* ``robot/<body>``   one ``Transform3D`` per MuJoCo body over time (about 100 Hz), with the
  body's geoms as static children ``robot/<body>/<geom>``

Every time series is on the ``time`` timeline (a duration, the log's sample time) and
is sent with ``send_columns``: one call per entity.  The file is written to a
temporary name beside ``rrd_path``, flushed and closed, and only then moved into place.
"""

from __future__ import annotations

import uuid
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.error_utils import RerunWarning

from atls.metrics import TORQUE_TOL
from atls.outputs import atomic_path

__all__ = [
    "record_experiment",
    "build_blueprint",
    "PlaneProjection",
    "joint_plane",
    "display_clip",
    "TIMELINE",
    "RECORDING_FPS",
]

TIMELINE = "time"
"""Name of the (duration) timeline every series is logged on."""

RECORDING_FPS = 100.0
"""Rate of the 3D robot poses and the moving point in the plane (decimated from the log)."""

PATH_POINTS = 721
"""Samples of the reference path ``Gamma(x)`` drawn in the plane."""

# Colours (RGB): signal first, then reference and bounds.
_BLUE = (31, 119, 180)
_ORANGE = (255, 127, 14)
_GREEN = (44, 160, 44)
_RED = (214, 39, 40)
_PURPLE = (148, 103, 189)
_GREY = (127, 127, 127)
_JOINT_COLORS = [_BLUE, _ORANGE, _GREEN, _PURPLE, (140, 86, 75), (227, 119, 194), (188, 189, 34)]


# --- the plane: where the path is drawn ------------------------------------------------


@dataclass(frozen=True)
class PlaneProjection:
    """How a run's joint positions become points of a plane (the "path in the plane" view).

    ``project(q)`` maps an ``(N, n)`` array of joint positions to ``(N, 2)`` points;
    ``labels`` name the two axes.  The default :func:`joint_plane` takes the first
    two joints; a robot whose path is an end-effector path can pass its own
    projection (e.g. forward kinematics of a tool site, dropping one axis).
    """

    project: Callable[[np.ndarray], np.ndarray]
    labels: tuple[str, str]


def joint_plane(setup) -> PlaneProjection | None:
    """The first two joints as the plane, for a robot whose joints are Cartesian
    coordinates (two slide joints, like the paper's robot): there the joint plane
    *is* the tool's plane.  ``None`` for any other robot, whose tool paths the 3D
    view draws instead.
    """
    m = setup.robot.mj_model
    names = tuple(setup.robot.joint_names)
    if len(names) != 2 or any(int(t) != mujoco.mjtJoint.mjJNT_SLIDE for t in m.jnt_type):
        return None
    return PlaneProjection(lambda q: np.asarray(q, dtype=float)[:, :2], (names[0], names[1]))


# --- helpers ----------------------------------------------------------------------------


def display_clip(u: np.ndarray, reference: np.ndarray | None = None, factor: float = 1.5) -> tuple[np.ndarray, float | None]:
    """Clip acceleration bounds to a display range; return ``(clipped, limit or None)``.

    ``U^+`` and ``U^-`` are infinite where ``Gamma'`` vanishes; a plot cannot show
    that.  The limit is ``factor`` times the larger of ``max |reference|`` and the
    99th percentile of the finite ``|u|``; ``None`` when nothing needed clipping.
    NaN stays NaN.
    """
    u = np.asarray(u, dtype=float)
    finite = u[np.isfinite(u)]
    scale = float(np.percentile(np.abs(finite), 99)) if finite.size else 0.0
    if reference is not None:
        ref = np.asarray(reference, dtype=float)
        ref = ref[np.isfinite(ref)]
        if ref.size:
            scale = max(scale, float(np.max(np.abs(ref))))
    limit = factor * scale if scale > 0 else 1.0
    with np.errstate(invalid="ignore"):
        outside = np.abs(u) > limit
    if not outside.any():
        return u, None
    return np.clip(u, -limit, limit), limit


def _has_bounds(log) -> bool:
    return bool(np.isfinite(log.v_max).any() or np.isfinite(log.u_max).any() or np.isfinite(log.u_min).any())


def _joint_labels(setup) -> list[str]:
    return [str(n) for n in setup.robot.joint_names]


def _series_style(names: Sequence[str], colors: Sequence[tuple[int, int, int]],
                  widths: Sequence[float] | None = None) -> rr.SeriesLines:
    return rr.SeriesLines(names=list(names), colors=[list(c) for c in colors],
                          widths=list(widths) if widths is not None else None)


def _md_value(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if v == 0.0:
            return "0"
        return f"{v:.4g}"
    return str(v)


def _metrics_markdown(result, notes: Iterable[str]) -> str:
    spec = result.spec
    lines = [f"# Run `{spec.name}`", "",
             f"* scaler: `{spec.scaler}`" + (f", options `{spec.options}`" if spec.options else ""),
             f"* noise: {spec.noise if spec.noise is not None else 'none'}",
             f"* simulated in {result.wall_s:.3f} s wall-clock", "",
             "| metric | value |", "|---|---|"]
    for k, v in result.metrics.items():
        lines.append(f"| {k} | {_md_value(v)} |")
    notes = list(notes)
    if notes:
        lines += ["", "## Notes", ""] + [f"* {n}" for n in notes]
    return "\n".join(lines) + "\n"


# --- robot geometry ---------------------------------------------------------------------


def _wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def _name(m: mujoco.MjModel, obj: mujoco.mjtObj, i: int, fallback: str) -> str:
    n = mujoco.mj_id2name(m, obj, i)
    if not n:
        return fallback
    return "".join(c if c.isalnum() or c in "_-." else "_" for c in n)


def _body_entities(m: mujoco.MjModel) -> list[str]:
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


def _log_robot_geometry(rec: rr.RecordingStream, root: str, m: mujoco.MjModel, bodies: list[str]) -> None:
    rec.log(root, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    taken: set[str] = set()
    for g in range(m.ngeom):
        arch = _geom_archetype(m, g)
        if arch is None:
            continue
        b = int(m.geom_bodyid[g])
        name = _name(m, mujoco.mjtObj.mjOBJ_GEOM, g, f"geom{g}")
        path = f"{root}/{bodies[b]}/{name}"
        if path in taken:
            path = f"{path}_{g}"
        taken.add(path)
        rec.log(path, rr.Transform3D(translation=m.geom_pos[g], quaternion=_wxyz_to_xyzw(m.geom_quat[g])),
                static=True)
        rec.log(path, arch, static=True)


def _body_poses(m: mujoco.MjModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def _moving_bodies(m: mujoco.MjModel) -> list[int]:
    """Bodies whose pose can change: those with a joint, or below one (not welded to the world)."""
    return [b for b in range(1, m.nbody) if int(m.body_weldid[b]) != 0]


# --- one run ----------------------------------------------------------------------------


def _record_run(rec: rr.RecordingStream, result, setup, plane: PlaneProjection | None) -> None:
    log = result.log
    name = result.spec.name
    base = f"runs/{name}"
    n = log.n
    limits = setup.robot.limits
    jl = _joint_labels(setup)
    jcol = [_JOINT_COLORS[i % len(_JOINT_COLORS)] for i in range(n)]
    t = np.asarray(log.t, dtype=float)
    if t.size == 0:
        rec.log(f"{base}/metrics", rr.TextDocument(_metrics_markdown(result, ["empty log"]),
                                                    media_type="text/markdown"), static=True)
        return
    times = [rr.TimeColumn(TIMELINE, duration=t)]
    notes: list[str] = []

    def series(path: str, values: np.ndarray, names: Sequence[str], colors, widths=None) -> None:
        values = np.ascontiguousarray(values, dtype=float)
        if values.ndim == 1:
            values = values[:, None]
        rec.send_columns(path, indexes=times, columns=rr.Scalars.columns(scalars=values))
        rec.log(path, _series_style(names, colors, widths), static=True)

    def constant(path: str, values: np.ndarray, names: Sequence[str], colors) -> None:
        """Constant lines over the run: two rows, at the first and the last sample."""
        v = np.asarray(values, dtype=float)
        rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=[t[0], t[-1]])],
                         columns=rr.Scalars.columns(scalars=np.vstack([v, v])))
        rec.log(path, _series_style(names, colors, [1.0] * len(names)), static=True)

    # Time-law: x and r, xdot and its bound, xddot and U bounds.
    bounded = _has_bounds(log)
    series(f"{base}/timelaw/x", np.column_stack([log.x, log.r]), ["x", "r"], [_BLUE, _RED])
    if bounded:
        series(f"{base}/timelaw/xdot", np.column_stack([log.xdot, log.v_max]), ["xdot", "xdot_max"],
               [_BLUE, _RED], [2.0, 1.0])
        u = np.column_stack([log.u_min, log.u_max])
        u_show, lim = display_clip(u, log.xddot)
        if lim is not None:
            notes.append(f"U bounds are clipped to ±{lim:.3g} in the plot (they are infinite where Gamma' = 0)")
        series(f"{base}/timelaw/xddot", np.column_stack([log.xddot, u_show]), ["xddot", "U_min", "U_max"],
               [_BLUE, _GREEN, _RED], [2.0, 1.0, 1.0])
    else:
        series(f"{base}/timelaw/xdot", log.xdot, ["xdot"], [_BLUE])
        series(f"{base}/timelaw/xddot", log.xddot, ["xddot"], [_BLUE])
        notes.append(f"scaler `{result.spec.scaler}` computes no bounds: xdot_max, U_min, U_max are not shown")

    # Joint torques and velocities with their bounds.
    series(f"{base}/joints/tau/applied", log.tau, [f"tau_{j}" for j in jl], jcol, [2.0] * n)
    series(f"{base}/joints/tau/command", log.tau_cmd, [f"tau_cmd_{j} (unsaturated)" for j in jl],
           [tuple(int(0.55 * c + 0.45 * 255) for c in col) for col in jcol], [1.0] * n)
    constant(f"{base}/joints/tau/bounds", np.concatenate([limits.tau_min, limits.tau_max]),
             [f"tau_min_{j}" for j in jl] + [f"tau_max_{j}" for j in jl], [_GREY] * (2 * n))
    series(f"{base}/joints/qdot/actual", log.qdot, [f"qdot_{j}" for j in jl], jcol, [2.0] * n)
    constant(f"{base}/joints/qdot/bounds", np.concatenate([limits.qdot_min, limits.qdot_max]),
             [f"qdot_min_{j}" for j in jl] + [f"qdot_max_{j}" for j in jl], [_GREY] * (2 * n))

    # Tracking error and saturations.
    series(f"{base}/error", np.linalg.norm(log.q_d - log.q, axis=1), ["||q_d - q||"], [_BLUE])
    over = np.maximum(log.tau_cmd - limits.tau_max, limits.tau_min - log.tau_cmd)
    tau_sat = (over > TORQUE_TOL * np.maximum(limits.tau_max, -limits.tau_min)).any(axis=1)
    sat = np.column_stack([tau_sat, log.vel_clipped > 0, log.infeasible]).astype(float)
    series(f"{base}/saturation", sat, ["torque saturated", "velocity clipped", "infeasible (U_max < U_min)"],
           [_RED, _ORANGE, _PURPLE])

    # Decimated sample indices for the 3D robot and the moving point.
    step = max(1, int(round(1.0 / (RECORDING_FPS * log.T))))
    idx = np.arange(0, log.length, step)
    if idx[-1] != log.length - 1:
        idx = np.append(idx, log.length - 1)
    times_dec = [rr.TimeColumn(TIMELINE, duration=t[idx])]

    # The path in the plane.
    if plane is not None:
        xs = np.linspace(setup.path.x_start, setup.path.x_end, PATH_POINTS)
        g = np.zeros((3, setup.path.n))
        gamma = np.empty((PATH_POINTS, setup.path.n))
        for i, x in enumerate(xs):
            setup.path.evaluate(float(x), g)
            gamma[i] = g[0]
        ref2 = plane.project(gamma)
        act2 = plane.project(log.q)
        rec.log(f"{base}/plane/reference", rr.LineStrips2D([ref2], colors=[_RED], radii=[0.002],
                                                           labels=["reference Gamma(x)"]), static=True)
        rec.log(f"{base}/plane/actual", rr.LineStrips2D([act2[idx]], colors=[_BLUE], radii=[0.002],
                                                        labels=["actual q"]), static=True)
        rec.send_columns(f"{base}/plane/robot", indexes=times_dec,
                         columns=rr.Points2D.columns(positions=act2[idx]))
        rec.log(f"{base}/plane/robot", rr.Points2D.from_fields(colors=[_BLUE], radii=[0.012]), static=True)
        notes.append(f"path in the plane: {plane.labels[0]} to the right, {plane.labels[1]} downwards "
                     "(Rerun's 2D views point y down)")

    # The robot in 3D: the visual model (meshes where the model names its URDF).
    m = visual_model(setup)
    bodies = _body_entities(m)
    root = f"{base}/robot"
    _log_robot_geometry(rec, root, m, bodies)
    moving = _moving_bodies(m)
    fixed = [b for b in range(1, m.nbody) if b not in moving]
    pos, quat = _body_poses(m, np.asarray(log.q)[idx])
    for b in fixed:
        rec.log(f"{root}/{bodies[b]}", rr.Transform3D(translation=pos[0, b], quaternion=quat[0, b]), static=True)
    for b in moving:
        rec.send_columns(f"{root}/{bodies[b]}", indexes=times_dec,
                         columns=rr.Transform3D.columns(translation=pos[:, b], quaternion=quat[:, b]))

    # The end effector's reference path (Gamma(x) through the forward kinematics) and its actual path.
    site = _tool_site(m)
    if site is not None:
        xs = np.linspace(setup.path.x_start, setup.path.x_end, PATH_POINTS)
        gamma = np.empty((xs.size, n))
        g = np.zeros((3, n))
        for i, xv in enumerate(xs):
            setup.path.evaluate(float(xv), g)
            gamma[i] = g[0]
        ref3 = _site_positions(m, site, gamma)
        act3 = _site_positions(m, site, np.asarray(log.q)[idx])
        rec.log(f"{root}/ee_reference", rr.LineStrips3D([ref3], colors=[_RED], radii=[0.003]), static=True)
        rec.log(f"{root}/ee_actual", rr.LineStrips3D([act3], colors=[_BLUE], radii=[0.003]), static=True)
        notes.append("3D view: the tool's reference path (red) and actual path (blue)")

    rec.log(f"{base}/metrics", rr.TextDocument(_metrics_markdown(result, notes), media_type="text/markdown"),
            static=True)


def _tool_site(m: mujoco.MjModel) -> int | None:
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool")
    return None if sid < 0 else sid


def _site_positions(m: mujoco.MjModel, site: int, q: np.ndarray) -> np.ndarray:
    d = mujoco.MjData(m)
    out = np.empty((q.shape[0], 3))
    for k in range(q.shape[0]):
        d.qpos[: q.shape[1]] = q[k]
        mujoco.mj_kinematics(m, d)
        out[k] = d.site_xpos[site]
    return out


def visual_model(setup) -> mujoco.MjModel:
    """The model drawn in 3D: the plant's, plus the URDF's meshes for a model generated
    from example-robot-data (they are looked up in the installed package now)."""
    from atls.arms import URDF_TEXT, add_visual_meshes

    m = setup.robot.mj_model
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_TEXT, i) for i in range(m.ntext)]
    if URDF_TEXT not in names:
        return m
    spec = mujoco.MjSpec.from_file(str(setup.robot.model_path))
    try:
        add_visual_meshes(spec)
    except (OSError, ValueError):
        return m  # the package's meshes are not to be found: primitives only
    return spec.compile()


# --- blueprint --------------------------------------------------------------------------


def _run_tab(name: str, with_plane: bool) -> rrb.Container:
    base = f"/runs/{name}"
    plots = rrb.Grid(
        rrb.TimeSeriesView(origin=f"{base}/timelaw/x", name="x and r"),
        rrb.TimeSeriesView(origin=f"{base}/timelaw/xdot", name="xdot and xdot_max"),
        rrb.TimeSeriesView(origin=f"{base}/timelaw/xddot", name="xddot and U bounds"),
        rrb.TimeSeriesView(origin=f"{base}/joints/tau", name="joint torques"),
        rrb.TimeSeriesView(origin=f"{base}/joints/qdot", name="joint velocities"),
        rrb.TimeSeriesView(origin=f"{base}/saturation", name="saturations"),
        grid_columns=3,
    )
    side = [rrb.Spatial3DView(origin=f"{base}/robot", name="robot")]
    if with_plane:
        side.insert(0, rrb.Spatial2DView(origin=f"{base}/plane", name="path in the plane"))
    side.append(rrb.Vertical(
        rrb.TimeSeriesView(origin=f"{base}/error", name="tracking error"),
        rrb.TextDocumentView(origin=f"{base}/metrics", name="metrics"),
    ))
    return rrb.Vertical(plots, rrb.Horizontal(*side), row_shares=[3, 2], name=name)


def build_blueprint(run_names: Sequence[str], with_plane: bool = True) -> rrb.Blueprint:
    """One tab per run, and a last tab comparing x and the tracking error of all runs."""
    tabs = [_run_tab(n, with_plane) for n in run_names]
    if len(run_names) > 1:
        tabs.append(rrb.Vertical(
            rrb.TimeSeriesView(origin="/runs", contents=[f"+ /runs/{n}/timelaw/x" for n in run_names],
                               name="x and r, all runs"),
            rrb.TimeSeriesView(origin="/runs", contents=[f"+ /runs/{n}/error" for n in run_names],
                               name="tracking error, all runs"),
            name="compare",
        ))
    return rrb.Blueprint(rrb.Tabs(*tabs), rrb.TimePanel(timeline=TIMELINE), collapse_panels=False)


# --- the experiment ---------------------------------------------------------------------


def record_experiment(rrd_path: str | Path, experiment_name: str, results: Sequence, setup, *,
                      plane: PlaneProjection | None | str = "joints") -> None:
    """Write every run of ``results`` into one ``.rrd`` file at ``rrd_path``, atomically.

    ``results`` are :class:`atls.run.RunResult` of one experiment, ``setup`` its
    :class:`atls.run.Setup`.  ``plane`` chooses the "path in the plane" view:
    ``"joints"`` (default, :func:`joint_plane`), a :class:`PlaneProjection`, or
    ``None`` to leave it out.  An existing file at ``rrd_path`` is replaced only
    when the whole recording has been written; on error it is left as it was.
    """
    rrd_path = Path(rrd_path)
    names = [r.spec.name for r in results]
    if len(set(names)) != len(names):
        raise ValueError(f"run names must be distinct, got {names}")
    proj = joint_plane(setup) if plane == "joints" else plane
    if isinstance(proj, str):
        raise ValueError(f"plane must be 'joints', a PlaneProjection or None, got {plane!r}")
    rec = rr.RecordingStream(f"atls_{experiment_name}", recording_id=str(uuid.uuid4()),
                             default_enabled=True)
    if not rr.is_enabled(rec):
        raise RuntimeError("Rerun logging is disabled (is the RERUN environment variable set to off?)")
    with atomic_path(rrd_path) as tmp, warnings.catch_warnings():
        # Rerun reports bad input as a warning and logs nothing: make it an error, so
        # that a recording with missing data never replaces a good file.
        warnings.simplefilter("error", RerunWarning)
        try:
            rec.save(tmp, default_blueprint=build_blueprint(names, proj is not None))
            rec.send_recording_name(experiment_name)
            for result in results:
                _record_run(rec, result, setup, proj)
            rec.flush()
        finally:
            rec.disconnect()
        if not tmp.stat().st_size:
            raise RuntimeError(f"Rerun wrote nothing to {tmp}")
