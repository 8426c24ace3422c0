"""The .rrd recording, read back with Rerun's own reader."""

from __future__ import annotations

import dataclasses
import os
from collections import defaultdict
from pathlib import Path
from types import SimpleNamespace

import mujoco
import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from atls.experiment.config import load_experiment
from atls.outputs.plots import display_clip
from atls.outputs.blueprint import NOMINAL_R, RUN_COLORS, rgb
from atls.outputs.recording import ERROR_FLOOR, TIMELINE, joint_plane, record_experiment
from atls.experiment.prepare import prepare
from atls.experiment.run import run

REPO_ROOT = Path(__file__).resolve().parents[1]

DURATION = 1.0


@pytest.fixture(scope="module")
def experiment():
    e = load_experiment("paper_cartesian")
    e = dataclasses.replace(e, duration=DURATION)
    s = prepare(e)
    results = [run(s, spec) for spec in e.runs]
    return e, s, results


@pytest.fixture(scope="module")
def recorded(experiment, tmp_path_factory):
    e, s, results = experiment
    path = tmp_path_factory.mktemp("rrd") / "paper.rrd"
    record_experiment(path, e.name, results, s)
    return path, Contents(path)


class Contents:
    """Every chunk of a file's recording, grouped by entity path (temporal and static apart)."""

    def __init__(self, path: Path) -> None:
        self.reader = RrdReader(path)
        self.entity_paths = set(self.reader.store().schema().entity_paths())
        self.temporal: dict[str, list[pa.RecordBatch]] = defaultdict(list)
        self.static: dict[str, list[pa.RecordBatch]] = defaultdict(list)
        for chunk in self.reader.stream():
            target = self.static if chunk.is_static else self.temporal
            target[chunk.entity_path].append(chunk.to_record_batch())

    def column(self, entity: str, component: str) -> tuple[np.ndarray, np.ndarray]:
        """``(time in s, values (N, K))`` of one list component, sorted by time."""
        ts, vs = [], []
        for rb in self.temporal[entity]:
            if component not in rb.schema.names:
                continue
            ts.append(rb.column(TIMELINE).cast(pa.int64()).to_numpy())
            col = rb.column(component)
            lengths = pa.compute.list_value_length(col).to_numpy(zero_copy_only=False)
            assert np.all(lengths == lengths[0]), f"{entity}: rows of different widths"
            flat = col.flatten()
            while pa.types.is_fixed_size_list(flat.type) or pa.types.is_list(flat.type):
                flat = flat.flatten()  # e.g. a list of 3-vectors (translations)
            vs.append(np.asarray(flat.to_numpy(zero_copy_only=False), dtype=float).reshape(len(col), -1))
        assert ts, f"{entity} has no temporal {component}"
        t = np.concatenate(ts)
        v = np.concatenate(vs)
        order = np.argsort(t, kind="stable")
        return t[order] * 1e-9, v[order]

    def scalars(self, entity: str) -> tuple[np.ndarray, np.ndarray]:
        return self.column(entity, "Scalars:scalars")

    def static_value(self, entity: str, component: str):
        for rb in self.static[entity]:
            if component in rb.schema.names:
                return rb.column(component).to_pylist()[-1]
        raise KeyError(f"{entity}: no static {component}")


def test_every_run_has_its_entities(experiment, recorded):
    _, _, results = experiment
    _, c = recorded
    for r in results:
        base = f"/runs/{r.spec.name}"
        for sub in ("timelaw/x", "timelaw/r", "timelaw/xdot", "timelaw/xddot", "joints/tau/applied",
                    "joints/tau/command", "joints/tau/bounds", "joints/qdot/actual", "joints/qdot/bounds", "error",
                    "error_log10", "saturation",
                    "metrics", "plane/reference", "plane/actual", "plane/robot",
                    "robot/link1", "robot/link2", "robot/link1/rail", "robot/link2/carriage", "robot/world/base"):
            assert f"{base}/{sub}" in c.entity_paths, f"{base}/{sub} missing"


def test_series_equal_the_log(experiment, recorded):
    _, _, results = experiment
    _, c = recorded
    n_samples = int(round(DURATION / 1e-3)) + 1
    for r in results:
        log = r.log
        base = f"/runs/{r.spec.name}"
        assert log.length == n_samples
        t, x = c.scalars(f"{base}/timelaw/x")
        assert t.shape == (n_samples,) and x.shape == (n_samples, 1)
        np.testing.assert_allclose(t, log.t, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(x[:, 0], log.x)
        _, r_ = c.scalars(f"{base}/timelaw/r")
        np.testing.assert_array_equal(r_[:, 0], log.r)
        _, tau = c.scalars(f"{base}/joints/tau/applied")
        np.testing.assert_array_equal(tau, log.tau)
        _, cmd = c.scalars(f"{base}/joints/tau/command")
        np.testing.assert_array_equal(cmd, log.tau_cmd)
        _, qdot = c.scalars(f"{base}/joints/qdot/actual")
        np.testing.assert_array_equal(qdot, log.qdot)
        _, e = c.scalars(f"{base}/error")
        np.testing.assert_allclose(e[:, 0], np.linalg.norm(log.q_d - log.q, axis=1))
        _, e_log = c.scalars(f"{base}/error_log10")
        np.testing.assert_allclose(e_log[:, 0], np.log10(np.maximum(e[:, 0], ERROR_FLOOR)))
        _, sat = c.scalars(f"{base}/saturation")
        assert sat.shape == (n_samples, 3)
        np.testing.assert_array_equal(sat[:, 1], (log.vel_clipped > 0).astype(float))


def test_filter_bounds_and_none_scaler(experiment, recorded):
    e, s, results = experiment
    _, c = recorded
    by_name = {r.spec.name: r for r in results}
    f = by_name["filter"].log
    _, xdot = c.scalars("/runs/filter/timelaw/xdot")
    np.testing.assert_array_equal(xdot, np.column_stack([f.xdot, f.v_max]))
    _, xddot = c.scalars("/runs/filter/timelaw/xddot")
    assert xddot.shape[1] == 3
    np.testing.assert_array_equal(xddot[:, 0], f.xddot)
    u_show, _ = display_clip(np.column_stack([f.u_min, f.u_max]), f.xddot)
    np.testing.assert_array_equal(xddot[:, 1:], u_show)
    assert c.static_value("/runs/filter/timelaw/xddot", "SeriesLines:names") == ["xddot", "U_min", "U_max"]
    # the `none` scaler has no bounds: xdot alone, no NaN columns
    _, xdot_none = c.scalars("/runs/no_filter/timelaw/xdot")
    assert xdot_none.shape[1] == 1
    np.testing.assert_array_equal(xdot_none[:, 0], by_name["no_filter"].log.xdot)
    # torque bounds: two rows with the limits
    t, b = c.scalars("/runs/filter/joints/tau/bounds")
    assert b.shape == (2, 4)
    np.testing.assert_array_equal(b[0], np.concatenate([s.robot.limits.tau_min, s.robot.limits.tau_max]))
    np.testing.assert_allclose(t, [0.0, DURATION], atol=1e-9)


def test_metrics_and_paths(experiment, recorded):
    _, s, results = experiment
    _, c = recorded
    r = results[1]
    doc = c.static_value(f"/runs/{r.spec.name}/metrics", "TextDocument:text")[0]
    assert "e_max" in doc and f"{r.metrics.e_max:.4g}" in doc
    ref = np.array(c.static_value(f"/runs/{r.spec.name}/plane/reference", "LineStrips2D:strips")[0])
    assert ref.shape[1] == 2 and ref.shape[0] > 100
    g = np.zeros((3, 2))
    s.path.evaluate(s.path.x_start, g)
    np.testing.assert_allclose(ref[0], g[0], atol=1e-6)
    s.path.evaluate(np.pi / 2, g)
    assert np.min(np.linalg.norm(ref - g[0], axis=1)) < 1e-2


def test_robot_poses_follow_q(experiment, recorded):
    _, _, results = experiment
    _, c = recorded
    log = results[0].log
    base = f"/runs/{results[0].spec.name}/robot"
    t1, p1 = c.column(f"{base}/link1", "Transform3D:translation")
    t2, p2 = c.column(f"{base}/link2", "Transform3D:translation")
    _, quat = c.column(f"{base}/link2", "Transform3D:quaternion")
    assert 90 <= t1.size <= 110  # decimated to about 100 Hz over 1 s
    idx = np.rint(t1 / 1e-3).astype(int)
    np.testing.assert_allclose(p1, np.column_stack([log.q[idx, 0], 0 * idx, 0 * idx]), atol=1e-6)
    np.testing.assert_allclose(p2, np.column_stack([log.q[idx, 0], log.q[idx, 1], 0.04 + 0 * idx]), atol=1e-6)
    np.testing.assert_allclose(quat, np.tile([0, 0, 0, 1], (t2.size, 1)), atol=1e-6)  # xyzw identity
    half = c.static_value(f"{base}/link2/carriage", "Boxes3D:half_sizes")
    np.testing.assert_allclose(half, [[0.06, 0.06, 0.03]], rtol=1e-6)


def blueprint_rows(path: Path) -> list[tuple[str, dict]]:
    """``(entity path, {component: value})`` for every row of the stored blueprint."""
    reader = RrdReader(path)
    (blueprint,) = reader.blueprints()
    rows = []
    for chunk in reader.stream(store=blueprint):
        rb = chunk.to_record_batch()
        names = [n for n in rb.schema.names if ":" in n]
        for row in rb.to_pylist():
            rows.append((str(chunk.entity_path), {n: row[n] for n in names if row[n] is not None}))
    return rows


def test_blueprint_is_stored(recorded):
    path, c = recorded
    reader = RrdReader(path)
    blueprints = reader.blueprints()
    assert len(blueprints) == 1
    assert blueprints[0].application_id == reader.recordings()[0].application_id
    names = set()
    for _, row in blueprint_rows(path):
        for col in ("ViewBlueprint:display_name", "ContainerBlueprint:display_name"):
            if col in row:
                names.update(v for v in row[col] if v)
    # titles say what the colours are, and the units (the paper's robot: m, the ellipse: rad)
    for view in ("x and r [rad] (x blue, r red)", "xdot [rad/s] (blue) and its bound xdot_max (red)",
                 "xddot [rad/s²] (blue), U_min (green), U_max (red)", "joint torques [N] (thick: applied",
                 "joint velocities [m/s]", "path in the plane (red: reference Gamma(x), blue: actual q)", "robot",
                 "x of each run and r (black)", "tracking error ||q_d - q|| of each run [m]", "log10 of the",
                 "xdot [rad/s] (this scaler computes no bounds)", "xddot [rad/s²] (no bounds)"):  # no_filter
        assert any(n.startswith(view) for n in names), (view, names)
    assert {"no_filter", "filter", "filter_noise", "no_filter_noise", "compare"} <= names


def test_run_tabs_have_no_legend_and_open_on_the_motion(recorded):
    """Legends covered the run plots: only the compare tab's three plots have one.  The time
    axes open on the motion plus a margin (the paper's runs complete at 8 s of 14; here,
    cut to 1 s, they do not complete, so the whole recording is shown)."""
    path, _ = recorded
    rows = [row for _, row in blueprint_rows(path)]
    hidden = [row for row in rows if row.get("PlotLegend:visible") == [False]]
    placed = [row for row in rows if "PlotLegend:corner" in row]
    assert len(hidden) == 4 * 7 and len(placed) == 3  # 7 plots in each of 4 run tabs; 3 compare plots
    assert not any(row.get("PlotLegend:visible") == [False] for row in placed)
    assert not any("TimeAxis:view_range" in row for _, row in blueprint_rows(path))


def compare_overrides(path: Path) -> dict[str, dict]:
    """The compare tab's visualizer overrides: ``{run entity: SeriesLines components}``."""
    out: dict[str, dict] = {}
    for entity, row in blueprint_rows(path):
        if "/ViewContents/overrides/" in entity and any(k.startswith("SeriesLines:") for k in row):
            target = entity.split("/ViewContents/overrides", 1)[1].rsplit("/visualizers/", 1)[0]
            out.setdefault(target, {}).update(row)
    return out


def test_compare_tab_tells_runs_apart(experiment, recorded):
    """Each run's x and errors in its own colour, named after it; r once, in black."""
    _, _, results = experiment
    path, _ = recorded
    over = compare_overrides(path)
    names = [r.spec.name for r in results]
    packed = [(int.from_bytes(bytes(rgb(RUN_COLORS[k])), "big") << 8) | 0xFF for k in range(len(names))]
    for k, n in enumerate(names):
        for entity in ("timelaw/x", "error", "error_log10"):
            style = over[f"/runs/{n}/{entity}"]
            assert style["SeriesLines:names"] == [n]
            assert style["SeriesLines:colors"] == [packed[k]]
        for entity in ("error", "error_log10"):
            assert over[f"/runs/{n}/{entity}"]["SeriesLines:aggregation_policy"] == [3]  # Max
    assert len(set(packed)) == len(names)
    # lines thinner in the order the viewer draws them (path order): coinciding runs stay visible
    widths = [over[f"/runs/{n}/timelaw/x"]["SeriesLines:widths"][0] for n in sorted(names)]
    assert widths == sorted(widths, reverse=True) and len(set(widths)) == len(widths)
    # every run follows the same r: drawn once, from the top-level entity (drawn last, on top), black
    assert not [e for e in over if e.endswith("/timelaw/r")]
    _, c = recorded
    _, r_ = c.scalars(NOMINAL_R)
    np.testing.assert_array_equal(r_[:, 0], results[0].log.r)
    assert c.static_value(NOMINAL_R, "SeriesLines:names") == ["r"]
    assert c.static_value(NOMINAL_R, "SeriesLines:colors") == [0x000000FF]
    contents = [row["ViewContents:query"] for _, row in blueprint_rows(path) if "ViewContents:query" in row]
    assert any(f"+ {NOMINAL_R}" in q for q in contents)


def test_a_run_with_its_own_r_gets_it_drawn(tmp_path):
    """A run whose r differs from the first run's has its own r in the compare tab, in its colour."""
    import rerun as rr
    from atls.outputs.blueprint import build_blueprint

    path = tmp_path / "own_r.rrd"
    rec = rr.RecordingStream("atls_own_r", recording_id="own-r")
    rec.save(path, default_blueprint=build_blueprint(["a", "b", "c"], own_r=[False, True, False]))
    rec.flush()
    rec.disconnect()
    over = compare_overrides(path)
    assert [e for e in over if e.endswith("/timelaw/r")] == ["/runs/b/timelaw/r"]
    assert over["/runs/b/timelaw/r"]["SeriesLines:names"] == ["r (b)"]
    assert over["/runs/b/timelaw/r"]["SeriesLines:colors"] == [(int.from_bytes(bytes(rgb(RUN_COLORS[1])), "big") << 8)
                                                               | 0xFF]


def test_atomic_write_and_distinct_ids(experiment, tmp_path):
    e, s, results = experiment
    path = tmp_path / "out.rrd"
    record_experiment(path, e.name, results[:1], s)
    record_experiment(path, e.name, results[:2], s)  # replaces the first
    assert sorted(os.listdir(tmp_path)) == ["out.rrd"]
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1
    paths = set(reader.store().schema().entity_paths())
    assert "/runs/filter/timelaw/x" in paths
    other = tmp_path / "other.rrd"
    record_experiment(other, e.name, results[:1], s)
    assert RrdReader(other).recordings()[0].recording_id != reader.recordings()[0].recording_id

    # a failing write leaves the existing file as it was, and no temporary file
    before = path.read_bytes()
    broken = SimpleNamespace(spec=SimpleNamespace(name="broken", scaler="none", noise=None, options={}),
                             log=None, metrics={}, wall_s=0.0)
    with pytest.raises(AttributeError):
        record_experiment(path, e.name, [results[0], broken], s)
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["other.rrd", "out.rrd"]
    with pytest.raises(ValueError):
        record_experiment(path, e.name, [results[0], results[0]], s)  # duplicate run names


_ALL_GEOMS = """
<mujoco model="geoms">
  <asset>
    <mesh name="tetra" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/>
  </asset>
  <worldbody>
    <geom type="plane" size="1 1 0.1"/>
    <body name="a">
      <joint name="j1" type="hinge" axis="0 0 1"/>
      <geom name="caps" type="capsule" size="0.02 0.1" pos="0.1 0 0" euler="0 1.5708 0"/>
      <geom name="cyl" type="cylinder" size="0.03 0.05"/>
      <body name="b" pos="0.2 0 0">
        <joint name="j2" type="hinge" axis="0 0 1"/>
        <geom name="ball" type="sphere" size="0.04"/>
        <geom name="egg" type="ellipsoid" size="0.02 0.03 0.04"/>
        <geom name="tet" type="mesh" mesh="tetra"/>
        <geom name="brick" type="box" size="0.01 0.02 0.03"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_geometry_of_every_geom_type(experiment, tmp_path):
    """A hinge robot with every geom type: the shapes are there, body poses move with q."""
    e, s, results = experiment
    m = mujoco.MjModel.from_xml_string(_ALL_GEOMS)
    robot = SimpleNamespace(mj_model=m, limits=s.robot.limits, joint_names=("j1", "j2"))
    fake = SimpleNamespace(robot=robot, path=s.path, timelaw=s.timelaw, experiment=e)
    path = tmp_path / "geoms.rrd"
    record_experiment(path, "geoms", results[:1], fake, plane=None)
    c = Contents(path)
    base = f"/runs/{results[0].spec.name}/robot"
    for geom, comp in (("a/caps", "Capsules3D:lengths"), ("a/cyl", "Cylinders3D:radii"),
                       ("b/ball", "Ellipsoids3D:half_sizes"), ("b/egg", "Ellipsoids3D:half_sizes"),
                       ("b/tet", "Mesh3D:vertex_positions"), ("b/brick", "Boxes3D:half_sizes")):
        assert c.static_value(f"{base}/{geom}", comp) is not None
    assert not any(p.startswith(f"{base}/world") for p in c.entity_paths)  # the plane is skipped
    assert not any("/plane/" in p for p in c.entity_paths)
    t, pos_b = c.column(f"{base}/b", "Transform3D:translation")
    idx = np.rint(t / 1e-3).astype(int)
    q1 = results[0].log.q[idx, 0]
    np.testing.assert_allclose(pos_b, np.column_stack([0.2 * np.cos(q1), 0.2 * np.sin(q1), 0 * q1]), atol=1e-6)
    _, quat_a = c.column(f"{base}/a", "Transform3D:quaternion")
    np.testing.assert_allclose(quat_a[:, 3], np.cos(q1 / 2), atol=1e-6)  # xyzw: w last


def test_display_clip():
    u = np.array([[-1.0, 2.0], [-np.inf, np.inf], [np.nan, 1.0]])
    clipped, lim = display_clip(u, np.array([0.5]))
    assert lim is not None and np.isfinite(clipped[1]).all()
    assert clipped[1, 0] == -lim and clipped[1, 1] == lim and np.isnan(clipped[2, 0])
    same, none = display_clip(np.array([1.0, -2.0]), None)
    assert none is None and np.array_equal(same, [1.0, -2.0])


def test_joint_plane_only_for_cartesian_robots(experiment):
    _, s, _ = experiment
    assert joint_plane(s).labels == ("q1", "q2")
    from atls.sim.robots import load_robot

    arm = load_robot(REPO_ROOT / "models" / "planar_2r.xml")  # two hinges: joints are angles
    assert joint_plane(SimpleNamespace(robot=arm)) is None


def test_what_a_reader_sees(experiment, recorded):
    """The metrics name the noise in words and the joint colours; 0/1 flags and the error keep
    their peaks when zoomed out (Max aggregation); the path labels that sat on top of each
    other at the start point are hidden."""
    _, _, results = experiment
    _, c = recorded
    noisy = next(r for r in results if r.spec.noise is not None)
    doc = c.static_value(f"/runs/{noisy.spec.name}/metrics", "TextDocument:text")[0]
    assert "NoiseSpec(" not in doc
    assert f"noise: {noisy.spec.noise.describe()}" in doc and "uniform, q 0.02 and qdot 0.08 peak to peak" in doc
    assert "joint colours in the torque and velocity plots: q1 blue, q2 orange" in doc
    quiet = next(r for r in results if r.spec.noise is None)
    assert "noise: none" in c.static_value(f"/runs/{quiet.spec.name}/metrics", "TextDocument:text")[0]
    name = results[0].spec.name
    for entity in ("saturation", "error", "error_log10"):
        assert c.static_value(f"/runs/{name}/{entity}", "SeriesLines:aggregation_policy") == [3]  # Max
    with pytest.raises(KeyError):  # continuous signals keep the viewer's default
        c.static_value(f"/runs/{name}/timelaw/x", "SeriesLines:aggregation_policy")
    for strip in ("reference", "actual"):
        assert c.static_value(f"/runs/{name}/plane/{strip}", "LineStrips2D:show_labels") == [False]


def test_full_length_recording_opens_on_the_motion(tmp_path):
    """With the paper's 14 s the runs complete at 8 s: the time axes open on [0, 9] s, and the
    log10 error plot spans whole decades around the runs' errors."""
    from atls.outputs.recording import _log_error_range, _time_shown

    e = load_experiment("paper_cartesian")
    s = prepare(e)
    results = [run(s, spec) for spec in e.runs[:2]]
    assert [r.metrics.t_complete for r in results] == [pytest.approx(8.0), pytest.approx(8.0)]
    assert _time_shown(results) == pytest.approx(9.0)
    lo, hi = _log_error_range(results)
    assert lo == int(lo) and hi == int(hi) and -10 <= lo <= -6 and hi == 0.0  # no_filter peaks at 0.16 m
    path = tmp_path / "full.rrd"
    record_experiment(path, e.name, results, s)
    ranges = [row["TimeAxis:view_range"] for _, row in blueprint_rows(path) if "TimeAxis:view_range" in row]
    assert ranges and all(r == ranges[0] for r in ranges)
    assert len(ranges) == 2 * 7 + 3
