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

from atls.config import load_experiment
from atls.display import display_clip
from atls.recording import TIMELINE, joint_plane, record_experiment
from atls.prepare import prepare
from atls.run import run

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
        for sub in ("timelaw/x", "timelaw/xdot", "timelaw/xddot", "joints/tau/applied", "joints/tau/command",
                    "joints/tau/bounds", "joints/qdot/actual", "joints/qdot/bounds", "error", "saturation",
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
        t, xr = c.scalars(f"{base}/timelaw/x")
        assert t.shape == (n_samples,)
        np.testing.assert_allclose(t, log.t, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(xr[:, 0], log.x)
        np.testing.assert_array_equal(xr[:, 1], log.r)
        _, tau = c.scalars(f"{base}/joints/tau/applied")
        np.testing.assert_array_equal(tau, log.tau)
        _, cmd = c.scalars(f"{base}/joints/tau/command")
        np.testing.assert_array_equal(cmd, log.tau_cmd)
        _, qdot = c.scalars(f"{base}/joints/qdot/actual")
        np.testing.assert_array_equal(qdot, log.qdot)
        _, e = c.scalars(f"{base}/error")
        np.testing.assert_allclose(e[:, 0], np.linalg.norm(log.q_d - log.q, axis=1))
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


def test_blueprint_is_stored(recorded):
    path, c = recorded
    reader = RrdReader(path)
    blueprints = reader.blueprints()
    assert len(blueprints) == 1
    assert blueprints[0].application_id == reader.recordings()[0].application_id
    names = set()
    for chunk in reader.stream(store=blueprints[0]):
        rb = chunk.to_record_batch()
        for col in ("ViewBlueprint:display_name", "ContainerBlueprint:display_name"):
            if col in rb.schema.names:
                names.update(v[0] if isinstance(v, list) else v for v in rb.column(col).to_pylist() if v)
    for view in ("x and r", "xdot and xdot_max", "xddot and U bounds", "joint torques", "joint velocities",
                 "path in the plane", "robot"):
        assert view in names
    assert {"no_filter", "filter", "filter_noise", "no_filter_noise"} <= names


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
    from atls.robots import load_robot

    arm = load_robot(REPO_ROOT / "models" / "planar_2r.xml")  # two hinges: joints are angles
    assert joint_plane(SimpleNamespace(robot=arm)) is None
