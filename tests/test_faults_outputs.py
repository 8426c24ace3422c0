"""Faults of the outputs: a full disk under every writer, and two atls processes writing into one folder.

Each test drives real ``atls`` processes on real folders: a small tmpfs that fills up (the
command must end with exit status 4 naming the file, never hang), and racing or killed
processes (exactly one writer per folder, held by a kernel lock that a killed process lets go).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from atls.core.errors import OutputExists
from atls.outputs.atomic import claimed, lock_path
from test_faults import PAPER_TEXT, leftovers

EXPERIMENT = "planar_2r_spline"
TIMEOUT_S = 90  # a few seconds each when all is well: past this a command hangs

TINY_SWEEP = """
[sweep]
run = "filter_noise"
seeds = 2
scaler = ["none", "atls"]
"""

MINI_SUITE = f"""
[suite]
name = "minibench"
description = "two scalers on one short experiment"
experiments = ["{EXPERIMENT}"]
scalers = ["none", "atls"]
seeds = 1
overrides = {{ "experiment.duration" = 1.0 }}
"""


def atls(args: list[str], cwd: Path, timeout: float = TIMEOUT_S) -> subprocess.CompletedProcess:
    """One real ``atls`` command; a hang fails the test (the process is killed) instead of blocking the suite."""
    try:
        return subprocess.run([sys.executable, "-m", "atls.cli", *args], cwd=cwd, capture_output=True, text=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"atls {' '.join(args)} hung: still running after {timeout} s (killed); "
                    f"stderr so far: {exc.stderr!r}")


def popen(args: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "atls.cli", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def sweep_config(tmp_path: Path) -> Path:
    """The paper's experiment shortened to 0.5 s, with a sweep of 4 runs."""
    p = tmp_path / "tiny.toml"
    p.write_text(PAPER_TEXT.replace("duration = 14.0", "duration = 0.5").replace(
        'name = "paper_cartesian"', 'name = "tiny"') + TINY_SWEEP)
    return p


def suite_config(tmp_path: Path) -> Path:
    p = tmp_path / "mini.toml"
    p.write_text(MINI_SUITE)
    return p


# --- a full disk ----------------------------------------------------------------------------


@pytest.fixture
def full_disk(tmp_path):
    """A 200 kB tmpfs: summary.json fits, a figure or the recording (about 3 MB) does not."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(mnt)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here (needs root; mount said: {r.stderr.strip()})")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


DISK_CASES = [  # the command, the file it fails on (under the disk)
    # Rerun's own file sink hung here for ever (every thread in a futex, signals ignored)
    (["run", EXPERIMENT, "--no-figures"], f"{EXPERIMENT}/{EXPERIMENT}.rrd"),
    (["run", EXPERIMENT, "--no-recording"], f"{EXPERIMENT}/fig"),  # matplotlib's PNG writer
]


@pytest.mark.slow
@pytest.mark.parametrize("args,file", DISK_CASES, ids=["recording", "figures"])
def test_full_disk_is_exit_4_naming_the_file_never_a_hang(tmp_path, full_disk, args, file):
    proc = atls([*args, "--out", str(full_disk)], tmp_path)
    assert proc.returncode == 4, proc.stdout + proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if not ln.startswith("atls: warning: ")]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert f"{full_disk}/{file}" in lines[0] and "No space left on device" in lines[0], lines[0]
    # no staging folder, no temporary file, no lock file, no empty experiment folder
    assert leftovers(full_disk) == []


# --- one writer per folder ------------------------------------------------------------------


def refused_by_a_writer(stderr: str, folder: Path) -> bool:
    return "another atls process" in stderr and str(folder) in stderr


@pytest.mark.slow
def test_two_runs_at_once_one_is_refused_and_the_winner_is_kept(tmp_path):
    args = ["run", EXPERIMENT, "--out", "out", "--no-figures", "--no-recording"]
    procs = [popen(args, tmp_path) for _ in range(2)]
    done = [(p, *p.communicate(timeout=TIMEOUT_S)) for p in procs]
    assert sorted(p.returncode for p, _, _ in done) == [0, 1], [err for _, _, err in done]
    (_, won_out, _), = [d for d in done if d[0].returncode == 0]
    (_, lost_out, lost_err), = [d for d in done if d[0].returncode == 1]
    folder = tmp_path / "out" / EXPERIMENT
    # refused as a live writer, or (started late) as the finished run it would have replaced
    assert refused_by_a_writer(lost_err, Path("out") / EXPERIMENT) or "already holds" in lost_err, lost_err
    if refused_by_a_writer(lost_err, Path("out") / EXPERIMENT):
        assert "running " not in lost_out  # refused before any simulation
    assert leftovers(tmp_path / "out") == [EXPERIMENT]  # the lock file is gone with its writer
    assert leftovers(folder) == ["summary.json"]
    # the folder holds the winner's run: its wall times are those the winner printed
    rows = json.loads((folder / "summary.json").read_text())["runs"]
    assert all(f"{r['wall_s']:.2f}" in won_out for r in rows), won_out


@pytest.mark.slow
def test_two_sweeps_at_once_one_is_refused(tmp_path):
    cfg = sweep_config(tmp_path)
    args = ["sweep", str(cfg), "--out", "out", "--limit", "1", "--workers", "1", "--no-progress"]
    procs = [popen(args, tmp_path) for _ in range(2)]
    done = [(p, *p.communicate(timeout=TIMEOUT_S)) for p in procs]
    assert sorted(p.returncode for p, _, _ in done) == [0, 1], [err for _, _, err in done]
    (_, _, lost_err), = [d for d in done if d[0].returncode == 1]
    assert refused_by_a_writer(lost_err, Path("out") / "tiny") or "already holds" in lost_err, lost_err
    import pyarrow.parquet as pq

    folder = tmp_path / "out" / "tiny"
    assert pq.read_table(folder / "runs.parquet").num_rows == 1  # one sweep's row, not two
    assert (folder / "stats.json").exists()
    assert not [n for n in leftovers(tmp_path / "out") if n != "tiny"]


def refused_at_once(args: list[str], tmp_path: Path, folder: Path) -> subprocess.CompletedProcess:
    """``atls ARGS --out out`` while this test process holds ``folder`` through the function atls
    uses: exit 1 at once, one line naming the folder and this process, nothing run."""
    with claimed(tmp_path / folder):
        proc = atls([*args, "--out", "out"], tmp_path)
        assert lock_path(tmp_path / folder).exists()
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert refused_by_a_writer(proc.stderr, folder) and f"pid {os.getpid()}" in proc.stderr, proc.stderr
    assert not [w for w in ("running ", "sweep ", "bench ") if w in proc.stdout], proc.stdout  # nothing started
    assert not lock_path(tmp_path / folder).exists()
    return proc


@pytest.mark.slow
def test_a_held_run_folder_is_refused_even_with_force_and_the_earlier_run_is_intact(tmp_path):
    first = atls(["run", EXPERIMENT, "--out", "out", "--no-figures", "--no-recording"], tmp_path)
    assert first.returncode == 0, first.stderr
    folder = tmp_path / "out" / EXPERIMENT
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    quick = ["--no-figures", "--no-recording", "--force"]
    refused_at_once(["run", EXPERIMENT, *quick], tmp_path, Path("out") / EXPERIMENT)
    # several experiments: every folder is claimed before the first experiment runs
    refused_at_once(["run", "paper_cartesian", EXPERIMENT, *quick], tmp_path, Path("out") / EXPERIMENT)
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before  # --force did not let them replace it
    assert leftovers(tmp_path / "out") == [EXPERIMENT]  # paper_cartesian's claim went with the refusal


WRITERS = {  # command, the folder it writes into (under out/)
    "compare": (["compare", EXPERIMENT, "--scalers", "none", "--no-figures", "--no-recording", "--force"],
                f"{EXPERIMENT}/compare"),
    "sweep": (["sweep", "{sweep}", "--limit", "1", "--workers", "1", "--no-progress", "--force"], "tiny"),
    "bench": (["bench", "{suite}", "--workers", "1", "--no-progress", "--no-recording", "--force"], "minibench"),
}


@pytest.mark.slow
@pytest.mark.parametrize("kind", list(WRITERS))
def test_a_held_folder_is_refused_by_every_writer(tmp_path, kind):
    args, sub = WRITERS[kind]
    args = [a.format(sweep=sweep_config(tmp_path), suite=suite_config(tmp_path)) for a in args]
    refused_at_once(args, tmp_path, Path("out") / sub)
    assert not (tmp_path / "out").exists()  # nothing written; the folders made for the lock are gone with it


@pytest.mark.slow
def test_the_lock_of_a_killed_run_does_not_block_the_next(tmp_path):
    folder = tmp_path / "out" / EXPERIMENT
    proc = popen(["run", EXPERIMENT, "--out", "out", "--no-figures", "--no-recording"], tmp_path)
    line = ""
    while "running " not in line:  # the lock is taken before any run
        line = proc.stdout.readline()
        assert line, proc.stderr.read()
    assert lock_path(folder).exists()
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=TIMEOUT_S)
    assert lock_path(folder).exists()  # left behind, but the kernel let go of its lock
    again = atls(["run", EXPERIMENT, "--out", "out", "--no-figures", "--no-recording"], tmp_path)
    assert again.returncode == 0, again.stderr
    assert leftovers(tmp_path / "out") == [EXPERIMENT]
    assert leftovers(folder) == ["summary.json"]


# --- the claim within one process -----------------------------------------------------------


def test_claims_nest_in_a_thread_and_refuse_another_thread(tmp_path):
    folder = tmp_path / "made" / "x"
    refused: list[BaseException] = []

    def other() -> None:
        try:
            with claimed(folder):
                pass
        except OutputExists as exc:
            refused.append(exc)

    with claimed(folder):
        with claimed(folder):  # the command claims, then its staging claims again
            assert lock_path(folder).exists()
        assert lock_path(folder).exists()  # still held by the outer claim
        t = threading.Thread(target=other)
        t.start()
        t.join()
    assert len(refused) == 1 and str(folder) in str(refused[0])
    # the folders made for the lock file are gone with it; the folder itself was never made
    assert not (tmp_path / "made").exists()
    with claimed(folder):  # and it can be taken again
        pass
