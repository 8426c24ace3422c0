"""Plugins: a scaler, a path kind and a time-law kind from an installed package of one's own.

The plugin package is written by the test into a folder with a real ``.dist-info``
(``entry_points.txt`` declaring ``atls.scalers``, ``atls.core.paths``, ``atls.core.timelaws``), put
on ``PYTHONPATH``: ``importlib.metadata`` finds it as it finds a pip-installed package, in
this process, in ``atls`` subprocesses, in the local pool's workers and on Ray's nodes.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import on_import_path

PLUGIN = '''
"""A plugin of one's own: a scaler, a path kind, a time-law kind."""
import math

import numpy as np

from atls.core.options import Option
from atls.scalers import PathSample


class Slowdown:
    """r(t) played at ``factor`` of its speed: x = r(factor t)."""

    name = "slowdown"
    atls_options = (Option("factor", float, 0.5, "speed factor", low=0.0, high=1.0, low_open=True),)

    def __init__(self, context, options):
        self.timelaw = context.timelaw
        self.factor = options["factor"]

    def reset(self):
        pass

    def sample(self, k, t, q, qdot):
        a = self.factor
        r, rdot, rddot = self.timelaw.evaluate(a * t)
        return PathSample(r, a * rdot, a * a * rddot, *self.timelaw.evaluate(t)[:2])


def undeclared(context, options):
    """A factory that declares no options: they reach it unchanged."""
    s = Slowdown(context, {"factor": options.get("factor", 0.5)})
    s.seen = dict(options)
    return s


class Line:
    """Gamma(x) = start + (end - start) x on [0, 1]."""

    def __init__(self, start, end):
        self.a = np.asarray(start, dtype=float)
        self.b = np.asarray(end, dtype=float) - self.a
        self.n, self.x_start, self.x_end = self.a.size, 0.0, 1.0

    def evaluate(self, x, out):
        out[0] = self.a + self.b * x
        out[1] = self.b
        out[2] = 0.0
        return out


class Cosine:
    """r(t) = (1 - cos(pi t / duration)) / 2: rest to rest from 0 to 1."""

    def __init__(self, duration):
        self.T = float(duration)
        self.t_end, self.r_end = self.T, 1.0

    def evaluate(self, t):
        if t >= self.T:
            return 1.0, 0.0, 0.0
        w = math.pi / self.T
        return 0.5 * (1 - math.cos(w * t)), 0.5 * w * math.sin(w * t), 0.5 * w * w * math.cos(w * t)
'''

ENTRY_POINTS = """
[atls.scalers]
slowdown = atls_demo_plugin:Slowdown
undeclared = atls_demo_plugin:undeclared
broken = atls_missing_module:Nothing

[atls.core.paths]
line = atls_demo_plugin:Line

[atls.core.timelaws]
cosine = atls_demo_plugin:Cosine
"""

CONFIG = """
[experiment]
name = "plugged"
duration = {duration}

[robot]
model = "cartesian_planar"
tau_max = [15.0, 15.0]
qdot_max = [0.65, 0.65]

[plant]
integrator = "RK4"
timestep = 1e-4

[controller]
kp = [200.0, 200.0]
kv = [60.0, 60.0]

[path]
kind = "line"
start = [0.0, 0.0]
end = [0.6, 0.3]

[timelaw]
kind = "cosine"
duration = 0.6

[[run]]
name = "filter"
scaler = "atls"

[[run]]
name = "slow"
scaler = "slowdown"
options = {{ factor = 0.8 }}

[[run]]
name = "by_reference"
scaler = "atls_demo_plugin:Slowdown"
"""

SWEEP = """
[[run]]
name = "noisy"
scaler = "slowdown"
noise = { kind = "uniform", q_pp = 1e-3, qdot_pp = 1e-2, seed = 1 }

[sweep]
run = "noisy"
seeds = 2
scaler = ["slowdown", "atls"]
"""


@pytest.fixture(scope="module")
def plugin(tmp_path_factory) -> Path:
    """A folder holding the plugin package and its .dist-info, on sys.path and PYTHONPATH."""
    root = tmp_path_factory.mktemp("site")
    (root / "atls_demo_plugin").mkdir()
    (root / "atls_demo_plugin" / "__init__.py").write_text(PLUGIN)
    info = root / "atls_demo_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: atls-demo-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    with on_import_path(root, "atls_demo_plugin"):
        yield root


def atls_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "atls.cli", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=600)


def write_config(folder: Path, duration: float = 3.5, sweep: bool = False) -> Path:
    p = folder / "plugged.toml"
    p.write_text(CONFIG.format(duration=duration) + (SWEEP if sweep else ""))
    return p


def test_list_shows_plugins_and_why_one_cannot_load(plugin, tmp_path):
    proc = atls_cli("list", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "slowdown" in out and "factor (a number in (0, 1], default 0.5)" in out
    assert "undeclared" in out and "options passed unchanged" in out
    assert "line" in out and "(start, end)" in out and "cosine" in out and "(duration)" in out
    assert "broken" in out and "atls_missing_module" in out


def test_atls_run_with_plugin_scaler_path_and_timelaw(plugin, tmp_path):
    cfg = write_config(tmp_path)
    proc = atls_cli("run", str(cfg), "--out", "runs", "--no-figures", "--no-recording", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    runs = {r["name"]: r for r in json.loads((tmp_path / "runs" / "plugged" / "summary.json").read_text())["runs"]}
    assert runs["slow"]["options"] == {"factor": 0.8}  # effective options, as declared
    assert runs["by_reference"]["options"] == {"factor": 0.5}  # the declared default
    assert runs["slow"]["scaler"] == "slowdown" and runs["by_reference"]["scaler"] == "atls_demo_plugin:Slowdown"
    for r in runs.values():
        assert r["finite"] and r["t_complete"] is not None
    # the plugin's own law: r(0.8 t) ends at 0.6 / 0.8 s; the filter, bound by qdot_max, later
    assert runs["slow"]["t_complete"] == pytest.approx(0.75, abs=1e-3)
    assert runs["filter"]["t_complete"] > 2.0 and runs["filter"]["torque_excess"] <= 1e-9


def test_plugin_option_errors_are_config_errors(plugin, tmp_path):
    cfg = write_config(tmp_path)
    cfg.write_text(cfg.read_text().replace("factor = 0.8", "factor = 2.0"))
    proc = atls_cli("run", str(cfg), "--out", "runs", cwd=tmp_path)
    assert proc.returncode == 2
    assert "run[1].options.factor: must be in (0, 1]" in proc.stderr and "Traceback" not in proc.stderr
    cfg.write_text(cfg.read_text().replace('scaler = "slowdown"', 'scaler = "broken"'))
    proc = atls_cli("run", str(cfg), "--out", "runs", cwd=tmp_path)
    assert proc.returncode == 2 and "run[1].scaler" in proc.stderr and "atls_missing_module" in proc.stderr


def test_undeclared_plugin_gets_its_options_unchanged(plugin):
    from atls import scalers
    from atls.experiment.config import parse_experiment
    from atls.experiment.prepare import prepare
    import tomllib

    doc = tomllib.loads(CONFIG.format(duration=0.05))
    doc["run"] = [{"name": "u", "scaler": "undeclared", "options": {"factor": 0.7, "anything": [1, 2]}}]
    e = parse_experiment("<test>", doc)
    assert e.run("u").options == {"factor": 0.7, "anything": [1, 2]}
    built = prepare(e).scaler(e.run("u")).scaler
    assert built.seen == {"factor": 0.7, "anything": [1, 2]} and built.factor == 0.7
    assert scalers.options_of("undeclared") is None


def test_compare_with_a_plugin_scaler(plugin, tmp_path):
    cfg = write_config(tmp_path)
    proc = atls_cli("compare", str(cfg), "--scalers", "none,atls,slowdown,atls_demo_plugin:Slowdown",
                    "--out", "runs", "--no-recording", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "slowdown" in proc.stdout
    summary = json.loads((tmp_path / "runs" / "plugged" / "compare" / "summary.json").read_text())
    names = [r["name"] for r in summary["runs"]]
    assert names == ["none", "atls", "slowdown", "atls_demo_plugin_Slowdown"]
    assert all("error" not in r for r in summary["runs"])


@pytest.mark.slow
def test_sweep_with_a_plugin_on_the_local_pool(plugin, tmp_path):
    cfg = write_config(tmp_path, duration=0.3, sweep=True)
    proc = atls_cli("sweep", str(cfg), "--workers", "2", "--out", "runs", "--no-progress", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    from atls.sweep import read_table

    rows = read_table(tmp_path / "runs" / "plugged" / "runs.parquet")
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    assert {r["scaler"] for r in rows} == {"slowdown", "atls"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_port(port: int, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.5)
    raise AssertionError(f"nothing listens on 127.0.0.1:{port}")


@pytest.mark.slow
def test_sweep_with_a_plugin_on_a_two_node_ray_cluster(plugin, tmp_path):
    """A head and a second node on the loopback address (``ray start --block``, our own processes:
    stopping them stops nothing else), the sweep through ``--address``."""
    pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]'; .ci/run installs it)")
    ray_cli = shutil.which("ray", path=str(Path(sys.executable).parent)) or shutil.which("ray")
    assert ray_cli, "the ray command comes with the ray package"
    port = _free_port()
    address = f"127.0.0.1:{port}"
    common = ["--num-cpus", "1", "--disable-usage-stats", "--block"]
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    logs = [open(tmp_path / f"ray_{i}.log", "w") for i in range(2)]
    nodes = [subprocess.Popen([ray_cli, "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port),
                               "--include-dashboard", "false", *common], stdout=logs[0], stderr=subprocess.STDOUT,
                              env=env, start_new_session=True)]
    try:
        _wait_port(port)
        nodes.append(subprocess.Popen([ray_cli, "start", "--address", address, "--node-ip-address", "127.0.0.1",
                                       *common], stdout=logs[1], stderr=subprocess.STDOUT, env=env,
                                      start_new_session=True))
        import ray

        ray.init(address=address, logging_level="ERROR", log_to_driver=False)
        try:
            for _ in range(120):  # the second node joins within seconds
                if len([n for n in ray.nodes() if n["Alive"]]) == 2:
                    break
                time.sleep(1)
            assert len([n for n in ray.nodes() if n["Alive"]]) == 2, (tmp_path / "ray_1.log").read_text()
        finally:
            ray.shutdown()
        cfg = write_config(tmp_path, duration=0.3, sweep=True)
        proc = atls_cli("sweep", str(cfg), "--backend", "ray", "--address", address, "--out", "runs",
                        "--no-progress", cwd=tmp_path)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert f"Ray at {address}" in proc.stdout
        from atls.sweep import read_table

        rows = read_table(tmp_path / "runs" / "plugged" / "runs.parquet")
        assert len(rows) == 4 and all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
        # the same rows as on the local pool (the runs depend on their parameters only)
        local = atls_cli("sweep", str(cfg), "--workers", "1", "--out", "local", "--no-progress", cwd=tmp_path)
        assert local.returncode == 0, local.stderr
        key = lambda r: r["run_id"]  # noqa: E731
        drop = ("wall_s", "realtime_factor")
        a = sorted(({k: v for k, v in r.items() if k not in drop} for r in rows), key=key)
        b = sorted(({k: v for k, v in r.items() if k not in drop}
                    for r in read_table(tmp_path / "local" / "plugged" / "runs.parquet")), key=key)
        assert a == b
    finally:
        for proc in reversed(nodes):  # SIGTERM to `ray start --block` stops that node's processes
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGTERM)
        for proc in nodes:
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
        for f in logs:
            f.close()
