"""A scaler that breaks (raises, returns garbage, exits) fails its own run, not the command.

The plugin scalers are written by the test into a folder on the import path and named by
``module:attribute`` reference.  Each broken one runs beside a good run through the real
``atls`` command in a subprocess: exit 3, the good run's row and the recording written, the
bad run's row saying why; a scaler that ends the process (``os._exit``) leaves nothing that
looks like a finished run.  In-process, the plant and the MuJoCo callback are left as they
were after a failed run, in every plant loop and control cycle.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import mujoco
import pytest
from conftest import on_import_path

from atls import api
from atls.experiment import run as run_module
from atls.experiment.spec import RunSpec
from atls.outputs.figures import FIGURE_FILES
from atls.scalers import ScalerError

REPO_ROOT = Path(__file__).resolve().parents[1]

PLUGIN = '''
"""Scalers that break at sample 30 (x = r(t) before that)."""
import math
import os

from atls.scalers import PathSample


class _Base:
    name = "broken"

    def __init__(self, context, options):
        self.timelaw = context.timelaw

    def reset(self):
        pass

    def good(self, t):
        r, rdot, rddot = self.timelaw.evaluate(t)
        return PathSample(r, rdot, rddot, r, rdot)


class Raises(_Base):
    def sample(self, k, t, q, qdot):
        if k == 30:
            raise RuntimeError("lost the plot")
        return self.good(t)


class ReturnsNone(_Base):
    def sample(self, k, t, q, qdot):
        return None if k == 30 else self.good(t)


class ReturnsShort(_Base):
    def sample(self, k, t, q, qdot):
        return (0.0, 0.0, 0.0) if k == 30 else self.good(t)


class ReturnsNaN(_Base):
    def sample(self, k, t, q, qdot):
        ps = self.good(t)
        return ps._replace(xdot=math.nan) if k >= 30 else ps


class ResetRaises(_Base):
    def reset(self):
        raise ValueError("cannot reset")

    def sample(self, k, t, q, qdot):
        return self.good(t)


class Exits(_Base):
    def sample(self, k, t, q, qdot):
        if k == 30:
            raise SystemExit(5)
        return self.good(t)


class HardExit(_Base):
    def sample(self, k, t, q, qdot):
        if k == 30:
            os._exit(7)
        return self.good(t)


class Slow(_Base):
    def sample(self, k, t, q, qdot):
        t0 = __import__("time").perf_counter()
        while __import__("time").perf_counter() - t0 < 2e-3:  # 2 ms of a 1 ms cycle
            pass
        return self.good(t)
'''

CONFIG = """
[experiment]
name = "faulty"
duration = {duration}
sample_time = 1e-3

[robot]
model = "planar_2r"

[controller]
kp = [400.0, 100.0]
kv = [80.0, 20.0]

[path]
kind = "joint_spline"
waypoints = [[-1.4, 0.6], [-0.3, 1.1], [0.6, 0.4], [1.2, -0.4]]
x_end = 1.0
bc = "clamped"

[timelaw]
kind = "trapezoidal"
end = 1.0
velocity = 2.0
accel = 10.0

[[run]]
name = "filter"
scaler = "atls"
"""

BAD_RUN = """
[[run]]
name = "{name}"
scaler = "broken_scalers:{name}"
"""

BROKEN = {"Raises": "raised RuntimeError: lost the plot (at broken_scalers.py:",
          "ReturnsNone": "returned NoneType, not a PathSample",
          "ReturnsShort": "returned tuple of 3 items, not a PathSample",
          "ReturnsNaN": "returned xdot = nan, not a finite number",
          "ResetRaises": "reset() raised ValueError: cannot reset (at broken_scalers.py:",
          "Exits": "raised SystemExit: 5 (at broken_scalers.py:"}


@pytest.fixture(scope="module")
def plugin_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("plugin")
    (root / "broken_scalers.py").write_text(PLUGIN)
    with on_import_path(root, "broken_scalers"):
        yield root


def atls(args: list[str], cwd: Path, plugin_root: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(plugin_root)}
    return subprocess.run([sys.executable, "-m", "atls.cli", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=120)


def config(folder: Path, bad: list[str], duration: float = 0.1) -> Path:
    """The 2R arm's spline: a good run ``filter`` (atls), then one run per scaler of ``bad``."""
    p = folder / f"faulty_{'_'.join(bad)}.toml"
    p.write_text(CONFIG.format(duration=duration) + "".join(BAD_RUN.format(name=b) for b in bad))
    return p


@pytest.mark.slow
def test_broken_scalers_fail_their_own_runs_only(tmp_path, plugin_root):
    done = atls(["run", str(config(tmp_path, [*BROKEN, "Slow"])), "--out", "out"], tmp_path, plugin_root)
    assert done.returncode == 3, done.stderr
    assert "Traceback" not in done.stderr
    assert f"atls: error: faulty: runs {', '.join(BROKEN)} failed" in done.stderr
    folder = tmp_path / "out" / "faulty"
    rows = {r["name"]: r for r in json.loads((folder / "summary.json").read_text())["runs"]}
    assert list(rows) == ["filter", *BROKEN, "Slow"]
    for name in ("filter", "Slow"):  # the good runs' rows are whole
        assert "error" not in rows[name] and rows[name]["finite"] and rows[name]["e_max"] > 0
    for name, words in BROKEN.items():
        row = rows[name]
        assert row["e_max"] is None and row["wall_s"] is None and row["scaler"] == f"broken_scalers:{name}"
        assert row["error"].startswith("scaler 'broken': ") and words in row["error"], row["error"]
        if name != "ResetRaises":
            assert "(k=30, t=0.03)" in row["error"]
        assert f"faulty/{name} failed: {row['error']}" in done.stdout
    # the recording and the figures of the runs that worked
    assert sorted(p.name for p in folder.iterdir()) == sorted(["faulty.rrd", "summary.json", FIGURE_FILES["fig6"],
                                                               FIGURE_FILES["fig7"]])
    assert (folder / "faulty.rrd").stat().st_size > 0
    # a slow scaler and runs that ended before the path did are told of, one line each
    lines = done.stderr.splitlines()
    slow = [ln for ln in lines if "real time" in ln]
    assert len(slow) == 1 and slow[0].startswith("atls: warning: faulty/Slow (broken_scalers:Slow): one sample() "
                                                 "call takes ")
    assert "more than the sample time 1 ms" in slow[0]
    late = sorted(ln for ln in lines if "did not complete" in ln)
    assert [ln.split(":")[2] for ln in late] == [" faulty/Slow (broken_scalers", " faulty/filter (atls)"]
    assert all("within the duration 0.1 s: x = " in ln and ln.endswith("x_end = 1") for ln in late)


@pytest.mark.slow
def test_a_scaler_that_ends_the_process_leaves_nothing_half_written(tmp_path, plugin_root):
    cfg = str(config(tmp_path, ["HardExit"]))
    for args in (["run", cfg], ["compare", cfg, "--scalers", "none,broken_scalers:HardExit"]):
        done = atls([*args, "--out", "out"], tmp_path, plugin_root)
        assert done.returncode == 7, done.stderr
        out = tmp_path / "out"
        assert not list(out.rglob("summary.json")) and not list(out.rglob(".atls-staging-*"))
        assert not list(out.rglob("*.rrd")) and not list(out.rglob("*.png"))


@pytest.mark.slow
def test_compare_fails_a_nan_scaler_and_warns_of_a_slow_one(tmp_path, plugin_root):
    cfg = config(tmp_path, [], duration=0.3)
    done = atls(["compare", str(cfg), "--scalers", "none,broken_scalers:ReturnsNaN,broken_scalers:Slow",
                 "--out", "out", "--no-figures", "--no-recording"], tmp_path, plugin_root)
    assert done.returncode == 3, done.stderr
    assert "atls: error: faulty: scalers broken_scalers_ReturnsNaN failed" in done.stderr
    rows = {r["name"]: r for r in json.loads((tmp_path / "out" / "faulty" / "compare" / "summary.json")
                                             .read_text())["runs"]}
    assert "returned xdot = nan, not a finite number" in rows["broken_scalers_ReturnsNaN"]["error"]
    assert "error" not in rows["none"] and "error" not in rows["broken_scalers_Slow"]
    slow = [ln for ln in done.stderr.splitlines() if "cannot run in real time" in ln]
    assert len(slow) == 1 and slow[0].startswith("atls: warning: faulty/broken_scalers_Slow (broken_scalers:Slow): ")
    late = [ln for ln in done.stderr.splitlines() if "did not complete within the duration 0.3 s" in ln]
    assert len(late) == 2  # none and Slow play r(t), whose move takes 0.7 s; the NaN one has no row to judge
    assert all(ln.startswith("atls: warning: faulty/") and "x_end = 1" in ln for ln in late)


LOOPS = [(loop, cycle) for loop, cycle in (("C", "C"), ("C", "Python"), ("Python", "Python"))
         if loop == "Python" or run_module.PLANT_LOOP == "C"]


@pytest.mark.filterwarnings("ignore:.*ends before the time-law does")
@pytest.mark.parametrize("loop,cycle", LOOPS, ids=[f"{a}-{b}" for a, b in LOOPS])
def test_after_a_failed_run_the_plant_is_reusable(plugin_root, loop, cycle):
    if cycle == "C" and run_module.lean.IMPLEMENTATION != "C":
        pytest.skip("the lean cycle is not built")
    p = api.prepare(api.load(config(plugin_root, [], duration=0.06)))
    first = run_module.run(p, "filter", plant_loop=loop, control_cycle=cycle)
    options = {"plant_loop": loop, "control_cycle": cycle}
    for bad, error in (("Exits", ScalerError), ("ReturnsShort", ScalerError), ("Raises", RuntimeError)):
        with pytest.raises(error, match=r"lost the plot|sample\(k=30, t=0\.03\)") as info:
            run_module.run(p, RunSpec("bad", f"broken_scalers:{bad}", {}), **options)
        assert "sample(k=30, t=0.03)" in run_module.failure_text(info.value)
        assert mujoco.get_mjcb_control() is None
    nan = RunSpec("bad", "broken_scalers:ReturnsNaN", {})
    assert not run_module.run(p, nan, **options).metrics.finite  # the run itself goes on; the commands judge it
    failed = run_module.attempt(p, nan, **options)
    assert isinstance(failed, run_module.RunFailure) and "sample(k=30, t=0.03) returned xdot = nan" in failed.error
    again = run_module.run(p, "filter", plant_loop=loop, control_cycle=cycle)
    assert again.log.table.tobytes() == first.log.table.tobytes()
    assert again.sample_us_median is not None and again.sample_us_median > 0
