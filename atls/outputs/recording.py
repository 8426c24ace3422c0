"""One Rerun recording (.rrd) of an experiment: every run's signals, its path and its robot.

``record_experiment(rrd_path, experiment_name, results, setup)`` writes all the
runs of one experiment into a single ``.rrd`` file, with a default blueprint
stored inside it (one tab per run and a compare tab, see :mod:`atls.outputs.blueprint`), so
that ``rerun file.rrd`` opens ready to read.

Entities, per run ``runs/<run name>/``:

* ``timelaw/x``      ``[x]`` and ``timelaw/r`` ``[r]`` (apart, so that the compare tab can
  show every run's x and one r)
* ``timelaw/xdot``   ``[xdot, xdot_max]`` (``[xdot]`` alone when the scaler has no bounds)
* ``timelaw/xddot``  ``[xddot, U_min, U_max]`` (U bounds clipped to a display range where
  they are infinite, see :func:`display_clip`; ``[xddot]`` alone without bounds)
* ``joints/tau/applied`` ``tau_i`` (the saturated command sent to the motors),
  ``joints/tau/command`` the unsaturated command (8), ``joints/tau/bounds`` the bounds (6)
  as two-row lines; ``joints/qdot/actual`` and ``joints/qdot/bounds`` likewise for (7)
* ``error``          ``||q_d - q||`` (true q); ``error_log10`` its log10 (floored at
  :data:`ERROR_FLOOR`), for the compare tab's log plot
* ``saturation``     0/1 series: torque command beyond its bound, joint velocity clipped,
  empty acceleration range
* ``metrics``        the run's metrics, a static markdown document
* ``plane/reference`` the path ``Gamma(x)`` in the plane (static line strip),
  ``plane/actual`` the travelled path (static line strip), ``plane/robot`` the point
  moving along it over time
* ``robot/<body>``   one ``Transform3D`` per MuJoCo body over time (about 100 Hz), with the
  body's geoms as static children ``robot/<body>/<geom>``

With more than one run, ``/timelaw/r`` holds the first run's r once more, at the top level: the
compare tab draws it from there, above the runs (the viewer draws a plot's entities in path order).

The 0/1 flags and the tracking error are drawn with the ``Max`` aggregation: zoomed out, a
pixel that holds a saturated sample shows 1 (the viewer's default averages it to 0.5).
The two line strips in the plane start at the same point, where their labels would lie on
top of each other: they are hidden (``show_labels=False``; the view's title says the colours).

Every time series is on the ``time`` timeline (a duration, the log's sample time) and
is sent with ``send_columns``: one call per entity.  Rerun encodes the recording into
memory (a few MB); atls then writes the bytes itself, to a temporary name beside
``rrd_path``, and only then moves the file into place.  Rerun's own file sink is not
used: on a full disk it blocks for ever instead of failing, and signals cannot stop it.
"""

from __future__ import annotations

import os
import uuid
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

# Rerun's own logger prints its complaints as several coloured lines; atls reports what goes
# wrong itself, in one line (set RUST_LOG to see Rerun's messages).
os.environ.setdefault("RUST_LOG", "off")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import rerun as rr  # noqa: E402
import rerun.blueprint as rrb  # noqa: E402
from rerun.error_utils import RerunWarning  # noqa: E402

from atls.outputs.blueprint import ERROR_LOG10, JOINT_COLORS, NOMINAL_R, TIMELINE, build_blueprint, joint_color_key, rgb
from atls.outputs.plots import display_clip, has_bounds
from atls.outputs.robot_view import body_entities, body_poses, log_robot_geometry, moving_bodies, site_positions, tool_site, visual_model
from atls.experiment.metrics import TORQUE_TOL
from atls.outputs.atomic import atomic_path
from atls.core.paths import points_along
from atls.experiment.units import units_of

__all__ = [
    "record_experiment",
    "build_blueprint",
    "PlaneProjection",
    "joint_plane",
    "TIMELINE",
    "RECORDING_FPS",
]

RECORDING_FPS = 100.0
"""Rate of the 3D robot poses and the moving point in the plane (decimated from the log)."""

PATH_POINTS = 721
"""Samples of the reference path ``Gamma(x)`` drawn in the plane."""

ERROR_FLOOR = 1e-12
"""Tracking errors below this (0 at the first sample) are logged as it in ``error_log10``."""

# Colours (the names the blueprint's view titles use): signal first, then reference and bounds.
_BLUE, _ORANGE, _GREEN, _RED, _PURPLE, _GREY = (rgb(c) for c in ("blue", "orange", "green", "red", "purple", "grey"))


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


def _joint_labels(setup) -> list[str]:
    return [str(n) for n in setup.robot.joint_names]


def _series_style(names: Sequence[str], colors: Sequence[tuple[int, int, int]],
                  widths: Sequence[float] | None = None, aggregation: str | None = None) -> rr.SeriesLines:
    """Names, colours and widths of a K-column series; ``aggregation`` is how the viewer
    combines the samples that fall in one pixel when zoomed out (its default,
    ``MinMaxAverage``, turns a 0/1 flag that toggles within a pixel into 0.5)."""
    return rr.SeriesLines(names=list(names), colors=[list(c) for c in colors],
                          widths=list(widths) if widths is not None else None, aggregation_policy=aggregation)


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
    # One line of prose, not a heading and a list: the panel is a third of a column high.
    lines = [f"**Run `{spec.name}`**: scaler `{spec.scaler}`"
             + (f", options `{spec.options}`" if spec.options else "")
             + f"; noise: {spec.noise.describe() if spec.noise is not None else 'none'}"
             + f"; simulated in {result.wall_s:.3f} s wall-clock", ""]
    # The notes (what the colours mean) before the long table, where a reader sees them
    # without scrolling.
    lines += [f"* {n}" for n in notes]
    lines += ["", "| metric | value |", "|---|---|"]
    for k, v in result.metrics.as_dict().items():
        lines.append(f"| {k} | {_md_value(v)} |")
    return "\n".join(lines) + "\n"


# --- one run ----------------------------------------------------------------------------


class _RunRecorder:
    """The entities of one run under ``runs/<name>``, one method per group; ``notes`` collects
    what the metrics panel should say about how they are drawn."""

    def __init__(self, rec: rr.RecordingStream, result, setup) -> None:
        self.rec, self.result, self.setup, self.log = rec, result, setup, result.log
        self.base = f"runs/{result.spec.name}"
        self.t = np.asarray(self.log.t, dtype=float)
        self.times = [rr.TimeColumn(TIMELINE, duration=self.t)]
        self.notes: list[str] = []
        step = max(1, int(round(1.0 / (RECORDING_FPS * self.log.T))))
        idx = np.arange(0, self.log.length, step)
        if idx.size and idx[-1] != self.log.length - 1:
            idx = np.append(idx, self.log.length - 1)
        self.idx = idx  # decimated samples for the 3D robot and the moving point
        self.times_dec = [rr.TimeColumn(TIMELINE, duration=self.t[idx])]

    def series(self, path: str, values: np.ndarray, names: Sequence[str], colors, widths=None,
               aggregation: str | None = None) -> None:
        """One K-column time series (every sample) and its static style."""
        values = np.ascontiguousarray(values, dtype=float)
        if values.ndim == 1:
            values = values[:, None]
        self.rec.send_columns(f"{self.base}/{path}", indexes=self.times, columns=rr.Scalars.columns(scalars=values))
        self.rec.log(f"{self.base}/{path}", _series_style(names, colors, widths, aggregation), static=True)

    def constant(self, path: str, values: np.ndarray, names: Sequence[str], colors) -> None:
        """Constant lines over the run: two rows, at the first and the last sample."""
        v = np.asarray(values, dtype=float)
        t = self.t
        self.rec.send_columns(f"{self.base}/{path}", indexes=[rr.TimeColumn(TIMELINE, duration=[t[0], t[-1]])],
                              columns=rr.Scalars.columns(scalars=np.vstack([v, v])))
        self.rec.log(f"{self.base}/{path}", _series_style(names, colors, [1.0] * len(names)), static=True)

    def timelaw(self) -> None:
        """x and r, xdot and its bound, xddot and the U bounds."""
        log = self.log
        # r wider than x: the viewer draws r first (path order), and where x follows r exactly
        # (no scaling) r still shows around it.
        self.series("timelaw/x", log.x, ["x"], [_BLUE], [1.5])
        self.series("timelaw/r", log.r, ["r"], [_RED], [3.5])
        if not has_bounds(log):
            self.series("timelaw/xdot", log.xdot, ["xdot"], [_BLUE])
            self.series("timelaw/xddot", log.xddot, ["xddot"], [_BLUE])
            self.notes.append(f"scaler `{self.result.spec.scaler}` computes no bounds: xdot_max, U_min, U_max "
                              "are not shown")
            return
        self.series("timelaw/xdot", np.column_stack([log.xdot, log.v_max]), ["xdot", "xdot_max"],
                    [_BLUE, _RED], [2.0, 1.0])
        u_show, lim = display_clip(np.column_stack([log.u_min, log.u_max]), log.xddot)
        if lim is not None:
            self.notes.append(f"U bounds are clipped to ±{lim:.3g} in the plot (they are infinite where Gamma' = 0)")
        self.series("timelaw/xddot", np.column_stack([log.xddot, u_show]), ["xddot", "U_min", "U_max"],
                    [_BLUE, _GREEN, _RED], [2.0, 1.0, 1.0])

    def joints(self) -> None:
        """Joint torques and velocities with their bounds."""
        log, limits, n = self.log, self.setup.robot.limits, self.log.n
        jl = _joint_labels(self.setup)
        jcol = [rgb(JOINT_COLORS[i % len(JOINT_COLORS)]) for i in range(n)]
        self.series("joints/tau/applied", log.tau, [f"tau_{j}" for j in jl], jcol, [2.0] * n)
        self.series("joints/tau/command", log.tau_cmd, [f"tau_cmd_{j} (unsaturated)" for j in jl],
                    [tuple(int(0.55 * c + 0.45 * 255) for c in col) for col in jcol], [1.0] * n)
        self.constant("joints/tau/bounds", np.concatenate([limits.tau_min, limits.tau_max]),
                      [f"tau_min_{j}" for j in jl] + [f"tau_max_{j}" for j in jl], [_GREY] * (2 * n))
        self.series("joints/qdot/actual", log.qdot, [f"qdot_{j}" for j in jl], jcol, [2.0] * n)
        self.constant("joints/qdot/bounds", np.concatenate([limits.qdot_min, limits.qdot_max]),
                      [f"qdot_min_{j}" for j in jl] + [f"qdot_max_{j}" for j in jl], [_GREY] * (2 * n))
        self.notes.append(f"joint colours in the torque and velocity plots: {joint_color_key(jl)}; thick: "
                          "applied torque or actual velocity, light: unsaturated torque command, grey: bounds")

    def tracking(self) -> None:
        """The tracking error and the saturations."""
        log, limits = self.log, self.setup.robot.limits
        err = np.linalg.norm(log.q_d - log.q, axis=1)
        self.series("error", err, ["||q_d - q||"], [_BLUE], aggregation="Max")
        with np.errstate(invalid="ignore"):  # NaN stays NaN (a gap in the plot)
            self.series(ERROR_LOG10, np.log10(np.maximum(err, ERROR_FLOOR)), ["log10 ||q_d - q||"], [_BLUE],
                        aggregation="Max")
        over = np.maximum(log.tau_cmd - limits.tau_max, limits.tau_min - log.tau_cmd)
        tau_sat = (over > TORQUE_TOL * np.maximum(limits.tau_max, -limits.tau_min)).any(axis=1)
        sat = np.column_stack([tau_sat, log.vel_clipped > 0, log.infeasible]).astype(float)
        self.series("saturation", sat, ["torque saturated", "velocity clipped", "infeasible (U_max < U_min)"],
                    [_RED, _ORANGE, _PURPLE], aggregation="Max")

    def plane(self, plane: PlaneProjection) -> None:
        """The path in the plane: the reference, the travelled path, the moving point."""
        rec, base, idx = self.rec, self.base, self.idx
        ref2 = plane.project(points_along(self.setup.path, PATH_POINTS))
        act2 = plane.project(self.log.q)
        # Both strips start at the same point, where the viewer would draw their labels on top
        # of each other: the labels stay for hovering, the view's title says the colours.
        rec.log(f"{base}/plane/reference", rr.LineStrips2D([ref2], colors=[_RED], radii=[0.002],
                                                           labels=["reference Gamma(x)"], show_labels=False),
                static=True)
        rec.log(f"{base}/plane/actual", rr.LineStrips2D([act2[idx]], colors=[_BLUE], radii=[0.002],
                                                        labels=["actual q"], show_labels=False), static=True)
        rec.send_columns(f"{base}/plane/robot", indexes=self.times_dec, columns=rr.Points2D.columns(positions=act2[idx]))
        rec.log(f"{base}/plane/robot", rr.Points2D.from_fields(colors=[_BLUE], radii=[0.012]), static=True)
        self.notes.append(f"path in the plane: {plane.labels[0]} to the right, {plane.labels[1]} downwards "
                          "(Rerun's 2D views point y down)")

    def robot(self) -> None:
        """The robot in 3D (meshes where the model names its URDF) and the tool's paths."""
        rec, idx = self.rec, self.idx
        m = visual_model(self.setup)
        bodies = body_entities(m)
        root = f"{self.base}/robot"
        log_robot_geometry(rec, root, m, bodies)
        moving = moving_bodies(m)
        pos, quat = body_poses(m, np.asarray(self.log.q)[idx])
        for b in range(1, m.nbody):
            if b not in moving:
                rec.log(f"{root}/{bodies[b]}", rr.Transform3D(translation=pos[0, b], quaternion=quat[0, b]),
                        static=True)
        for b in moving:
            rec.send_columns(f"{root}/{bodies[b]}", indexes=self.times_dec,
                             columns=rr.Transform3D.columns(translation=pos[:, b], quaternion=quat[:, b]))
        site = tool_site(m)
        if site is not None:
            ref3 = site_positions(m, site, points_along(self.setup.path, PATH_POINTS))
            act3 = site_positions(m, site, np.asarray(self.log.q)[idx])
            rec.log(f"{root}/ee_reference", rr.LineStrips3D([ref3], colors=[_RED], radii=[0.003]), static=True)
            rec.log(f"{root}/ee_actual", rr.LineStrips3D([act3], colors=[_BLUE], radii=[0.003]), static=True)
            self.notes.append("3D view: the tool's reference path (red) and actual path (blue)")

    def metrics(self, extra: Sequence[str] = ()) -> None:
        self.rec.log(f"{self.base}/metrics", rr.TextDocument(_metrics_markdown(self.result, [*self.notes, *extra]),
                                                             media_type="text/markdown"), static=True)


def _record_run(rec: rr.RecordingStream, result, setup, plane: PlaneProjection | None) -> None:
    r = _RunRecorder(rec, result, setup)
    if r.t.size == 0:
        r.metrics(["empty log"])
        return
    r.timelaw()
    r.joints()
    r.tracking()
    if plane is not None:
        r.plane(plane)
    r.robot()
    r.metrics()


def _record_nominal_r(rec: rr.RecordingStream, first) -> None:
    """r(t) once more, the first run's, at :data:`atls.outputs.blueprint.NOMINAL_R`: the compare tab
    draws it from there, above the runs (the viewer draws entities in path order)."""
    log = first.log
    if log is None or not log.length:
        return
    rec.send_columns(NOMINAL_R, indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(log.t, dtype=float))],
                     columns=rr.Scalars.columns(scalars=np.asarray(log.r, dtype=float)[:, None]))
    rec.log(NOMINAL_R, _series_style(["r"], [rgb("black")], [1.5]), static=True)


# --- the blueprint's inputs -------------------------------------------------------------


def _own_r(results: Sequence) -> list[bool]:
    """For each run, whether its r(t) differs from the first run's (then the compare tab draws it)."""
    out: list[bool] = []
    first = None
    for k, res in enumerate(results):
        r = None if res.log is None else np.asarray(res.log.r, dtype=float)
        if k == 0:
            first = r
            out.append(False)
        else:
            out.append(not (r is not None and first is not None and r.shape == first.shape
                            and np.allclose(r, first, equal_nan=True)))
    return out


def _time_shown(results: Sequence) -> float | None:
    """Where the time axes end when the recording opens: a little after the last run reached
    the end of its path (the paper's runs end at 8 s of 14; the rest is the robot at rest).
    ``None`` (the whole recording) when a run never reached it."""
    done = [getattr(r.metrics, "t_complete", None) for r in results if r.log is not None and r.log.length]
    if not done or any(t is None for t in done):
        return None
    t_end = max(float(r.log.t[-1]) for r in results if r.log is not None and r.log.length)
    last = max(float(t) for t in done)
    return min(t_end, last + max(1.0, 0.1 * last))


def _log_error_range(results: Sequence) -> tuple[float, float] | None:
    """y range of the compare tab's log10 error plot: whole decades from the smallest run's 5th
    percentile (so the first samples, 1e-13 m and less, do not squeeze the rest) to the peak."""
    lows, highs = [], []
    for r in results:
        if r.log is None or not r.log.length:
            continue
        e = np.linalg.norm(np.asarray(r.log.q_d) - np.asarray(r.log.q), axis=1)
        e = e[np.isfinite(e) & (e > ERROR_FLOOR)]
        if e.size:
            lows.append(np.log10(np.percentile(e, 5)))
            highs.append(np.log10(e.max()))
    if not lows:
        return None
    lo, hi = float(np.floor(min(lows))), float(np.ceil(max(highs)))
    return lo, (hi if hi > lo else lo + 1.0)


def _blueprint(results: Sequence, setup, with_plane: bool) -> rrb.Blueprint:
    bounded = [r.log is not None and bool(r.log.length) and has_bounds(r.log) for r in results]
    return build_blueprint([r.spec.name for r in results], with_plane, own_r=_own_r(results), bounded=bounded,
                           t_show=_time_shown(results), log_error_range=_log_error_range(results),
                           units=units_of(setup.robot, setup.path))


# --- the experiment ---------------------------------------------------------------------


def record_experiment(rrd_path: str | Path, experiment_name: str, results: Sequence, setup, *,
                      plane: PlaneProjection | None | str = "joints") -> None:
    """Write every run of ``results`` into one ``.rrd`` file at ``rrd_path``, atomically.

    ``results`` are :class:`atls.experiment.run.RunResult` of one experiment, ``setup`` its
    :class:`atls.experiment.run.Setup`.  ``plane`` chooses the "path in the plane" view:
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
    with atomic_path(rrd_path) as tmp:  # a full disk is an OSError here: atomic_path makes it a WriteError
        with warnings.catch_warnings():
            # Rerun reports bad input as a warning and logs nothing: make it an error, so
            # that a recording with missing data never replaces a good file.
            warnings.simplefilter("error", RerunWarning)
            data = _encode(rec, results, setup, proj, experiment_name)
        if not data:
            raise RuntimeError(f"Rerun encoded nothing for {rrd_path}")
        with open(tmp, "wb") as f:
            f.write(data)


def _encode(rec: rr.RecordingStream, results: Sequence, setup, proj: PlaneProjection | None,
            experiment_name: str) -> bytes:
    """The whole recording as the bytes of an ``.rrd`` file, the default blueprint included
    (as :meth:`rerun.RecordingStream.save` stores it: the default, not made active)."""
    memory = rec.memory_recording()
    try:
        rec.send_blueprint(_blueprint(results, setup, proj is not None), make_active=True, make_default=True)
        rec.send_recording_name(experiment_name)
        for result in results:
            _record_run(rec, result, setup, proj)
        if len(results) > 1:
            _record_nominal_r(rec, results[0])
        return memory.drain_as_bytes()
    finally:
        rec.disconnect()
