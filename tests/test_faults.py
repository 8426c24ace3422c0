"""Faults a user meets: Ctrl-C or a kill in the middle of a run, a full disk.

Each test drives a real ``atls`` process and then looks at the output folder: an
interrupted run leaves nothing that looks like a finished one, a later run cleans
up what a killed one left, and a write that fails is one line naming the file.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
PAPER_TEXT = (REPO_ROOT / "experiments" / "paper_cartesian.toml").read_text()


def short_config(tmp_path: Path, duration: float = 6.0) -> Path:
    p = tmp_path / "short.toml"
    p.write_text(PAPER_TEXT.replace("duration = 14.0", f"duration = {duration}")
                 .replace('name = "paper_cartesian"', 'name = "short"'))
    return p


def start(args: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "atls.cli", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def wait_for(pred, timeout: float = 120.0, what: str = "") -> None:
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def errors(err: str) -> list[str]:
    """The lines of ``err`` that are not warnings (the short config warns that it ends before its time-law)."""
    return [line for line in err.strip().splitlines() if not line.startswith("atls: warning:")]


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


@pytest.mark.slow
def test_ctrl_c_during_the_simulation_leaves_nothing(tmp_path):
    cfg = short_config(tmp_path)
    proc = start(["run", str(cfg), "--out", "out"], tmp_path)
    line = ""
    while "running short/filter " not in line:  # the second run is being simulated
        line = proc.stdout.readline()
        assert line, proc.stderr.read()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert errors(err) == ["atls: interrupted (run); nothing of the unfinished work was kept"]
    assert "Traceback" not in err
    assert leftovers(tmp_path / "out") == []  # no empty experiment folder either


@pytest.mark.slow
def test_ctrl_c_during_the_figures_then_a_run_without_force(tmp_path):
    cfg = short_config(tmp_path)
    folder = tmp_path / "out" / "short"
    proc = start(["run", str(cfg), "--out", "out"], tmp_path)

    def recording_staged() -> bool:  # the recording is written before the figures
        return folder.exists() and any(folder.glob(".atls-staging-*/short.rrd"))

    wait_for(recording_staged, what="the staged recording")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert leftovers(tmp_path / "out") == []
    # the next run is not refused: nothing of the interrupted one looks like an earlier run
    done = subprocess.run([sys.executable, "-m", "atls.cli", "run", str(cfg), "--out", "out", "--no-figures"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert leftovers(folder) == ["short.rrd", "summary.json"]


@pytest.mark.slow
def test_sigterm_is_like_ctrl_c(tmp_path):
    cfg = short_config(tmp_path)
    proc = start(["run", str(cfg), "--out", "out"], tmp_path)
    line = ""
    while "running short/" not in line:
        line = proc.stdout.readline()
        assert line, proc.stderr.read()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "atls: interrupted" in err
    assert leftovers(tmp_path / "out") == []


@pytest.mark.slow
def test_a_killed_run_is_cleaned_up_by_the_next(tmp_path):
    """SIGKILL while the run is staged leaves a staging folder; a later run removes it, and the files
    of a finished run appear only with its summary."""
    cfg = short_config(tmp_path, duration=2.0)
    folder = tmp_path / "out" / "short"
    args = ["run", str(cfg), "--out", "out", "--no-figures"]
    first = subprocess.run([sys.executable, "-m", "atls.cli", *args], cwd=tmp_path, capture_output=True,
                           text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    before = json.loads((folder / "summary.json").read_text())
    proc = start([*args, "--force"], tmp_path)
    wait_for(lambda: any(folder.glob(".atls-staging-*")), what="the staging folder")
    proc.kill()
    proc.communicate(timeout=60)
    stale = [p.name for p in folder.iterdir() if p.name.startswith(".")]
    assert stale and all(n.startswith(".atls-staging-") for n in stale)
    # the finished earlier run is still whole
    assert json.loads((folder / "summary.json").read_text()) == before
    again = subprocess.run([sys.executable, "-m", "atls.cli", *args, "--force"], cwd=tmp_path,
                           capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert leftovers(folder) == ["short.rrd", "summary.json"]


@pytest.fixture
def small_disk(tmp_path):
    """A 2 MB tmpfs: room for summary.json and a figure, not for the recording."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({r.stderr.strip()})")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


@pytest.mark.slow
def test_disk_full_is_one_line_naming_the_file(tmp_path, small_disk):
    cfg = short_config(tmp_path, duration=3.0)
    proc = subprocess.run([sys.executable, "-m", "atls.cli", "run", str(cfg), "--out", str(small_disk)],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 4, proc.stdout + proc.stderr
    lines = errors(proc.stderr)
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "short.rrd" in lines[0] and "No space left on device" in lines[0], lines[0]
    assert leftovers(small_disk) == []  # nothing half-written, no staging folder


@pytest.mark.slow
def test_ctrl_c_during_a_sweep_keeps_its_table_and_publishes_no_statistics(tmp_path):
    proc = start(["sweep", "paper_cartesian_sweep", "--seeds", "2", "--out", "sw", "--no-progress"], tmp_path)
    folder = tmp_path / "sw" / "paper_cartesian_sweep"
    wait_for((folder / "runs.parquet").exists, what="the table of the first finished run")
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted: " in err and "`--resume` runs the rest" in err
    # the workers' pool is joined before the process ends: no semaphores left for the resource tracker
    assert "Traceback" not in err and "leaked" not in err, err
    assert leftovers(folder) == ["runs.parquet"]  # no stats.json, no plots

    import pyarrow.parquet as pq

    assert 1 <= pq.read_table(folder / "runs.parquet").num_rows < 84
