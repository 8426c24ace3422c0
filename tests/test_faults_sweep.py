"""Faults of a sweep a user meets: a resume whose settings changed, a table of an older atls, a kill,
plugins that exit or kill their worker, a script without ``if __name__ == "__main__":``, absurd
grids and gains.

Tiny sweeps of the paper's experiment cut to 0.5 s (as in tests/test_sweep.py); the plugins are
scalers of one's own put on the import path of the spawned workers (tests/conftest.py).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from conftest import PLAIN_SCALER, plugin_module

from atls import sweep as sw
from atls.cli import main
from atls.core.errors import ConfigError
from atls.core.errors import GainWarning
from atls.sweep.runner import WRITE_CAP_S
from atls.sweep.table import TABLE_FORMAT, read_metadata, read_table, write_table

REPO_ROOT = Path(__file__).resolve().parents[1]
PAPER_TEXT = (REPO_ROOT / "experiments" / "paper_cartesian.toml").read_text()

SMALL = '[sweep]\nrun = "filter_noise"\nseeds = 2\nscaler = ["none", "atls"]\n'

PLUGIN = '''
"""Scalers of one's own that misbehave, for the sweep's fault tests."""
import os
import sys
import time
''' + PLAIN_SCALER + '''

class Exits(Plain):
    """Calls sys.exit(5) in the middle of the run."""

    def sample(self, k, t, q, qdot):
        if k == 50:
            sys.exit(5)
        return super().sample(k, t, q, qdot)


class Kills(Plain):
    """Kills its worker process in the middle of the run."""

    def sample(self, k, t, q, qdot):
        if k == 50:
            os._exit(7)
        return super().sample(k, t, q, qdot)


class Marked(Plain):
    """Appends the time each run starts to the file $ATLS_TEST_MARKS."""

    def reset(self):
        with open(os.environ["ATLS_TEST_MARKS"], "a") as f:
            f.write(f"{time.time()!r}\\n")
'''


def config(folder: Path, sweep_text: str = SMALL, name: str = "tiny", duration: float = 0.5) -> Path:
    text = PAPER_TEXT.replace("duration = 14.0", f"duration = {duration}").replace(
        'name = "paper_cartesian"', f'name = "{name}"')
    p = folder / f"{name}.toml"
    p.write_text(text + sweep_text)
    return p


@pytest.fixture(scope="module")
def plugin(tmp_path_factory):
    with plugin_module(tmp_path_factory.mktemp("plugin"), "sweep_faults_plugin", PLUGIN) as root:
        yield root


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """A finished sweep of 4 runs (2 seeds x 2 scalers): its folder, to copy and resume."""
    tmp = tmp_path_factory.mktemp("done")
    cfg = config(tmp)
    assert main(["sweep", str(cfg), "--out", str(tmp / "out"), "--workers", "2", "--no-progress"]) == 0
    return tmp


def copy_of(done: Path, tmp_path: Path, sweep_text: str) -> tuple[Path, Path]:
    """The finished sweep's folder copied under ``tmp_path`` and its config with ``sweep_text``."""
    shutil.copytree(done / "out", tmp_path / "out")
    return config(tmp_path, sweep_text), tmp_path / "out" / "tiny" / "runs.parquet"


def resume(cfg: Path, tmp_path: Path) -> int:
    return main(["sweep", str(cfg), "--out", str(tmp_path / "out"), "--workers", "2", "--no-progress", "--resume"])


# --- defect 2: a resume must never mix settings ---------------------------------------------------


CHANGES = [
    ("options", SMALL + "options.atls = { torque_margin = 0.3 }\n", "sweep.options.atls", "torque_margin"),
    ("base noise", SMALL + 'noise = { kind = "uniform", q_pp = 3e-2, qdot_pp = 8e-2 }\n', "sweep.noise", "0.03"),
    ("template run", SMALL.replace('"filter_noise"', '"no_filter_noise"'), "sweep.run", "no_filter_noise"),
]


@pytest.mark.parametrize("desc,text,key,value", CHANGES, ids=[c[0] for c in CHANGES])
def test_resume_with_changed_settings_is_refused(done, tmp_path, capsys, desc, text, key, value):
    cfg, table = copy_of(done, tmp_path, text)
    before = table.read_bytes()
    capsys.readouterr()
    assert resume(cfg, tmp_path) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert "Traceback" not in "".join(lines)
    errors = [ln for ln in lines if ln.startswith("atls: error: ")]  # the experiment's warnings aside
    assert len(errors) == 1
    err = errors[0]
    assert str(table) in err and "other settings" in err and f"{key}:" in err and value in err
    assert "--force" in err
    assert table.read_bytes() == before  # not a row added


def test_more_seeds_resume_and_run_only_the_new_ones_and_infrastructure_failures(done, tmp_path, capsys):
    """seeds 2 -> 3: the two new points run, the four old rows stay as they were; a kept row that failed
    for a reason not its own (``retry``) is run again, one that failed for its own is not."""
    cfg, table = copy_of(done, tmp_path, SMALL.replace("seeds = 2", "seeds = 3"))
    rows = read_table(table)
    lost = dict(rows[0], status="failed", error="Ray: NodeDiedError: the node died", retry=True, e_max=None)
    own = dict(rows[1], status="failed", error="the worker process died while running it", retry=False)
    write_table(table, [lost, own, *rows[2:]], read_metadata(table))
    capsys.readouterr()
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "out"), "--workers", "2", "--no-progress",
                 "--resume"]) == 3  # the kept failed row of its own
    out = capsys.readouterr().out
    assert "6 runs (4 done before, 2 to run now)" in out
    assert "3 runs in" in out  # the 2 new seeds and the retried row
    after = {r["run_id"]: r for r in read_table(table)}
    assert len(after) == 6 and sorted(r["seed"] for r in after.values()) == [1, 1, 2, 2, 3, 3]
    assert after[lost["run_id"]]["status"] == "ok" and after[lost["run_id"]]["e_max"] == rows[0]["e_max"]
    assert after[own["run_id"]] == own
    for r in rows[2:]:  # kept as they were, timings included
        assert after[r["run_id"]] == r
    assert read_metadata(table)["table_format"] == TABLE_FORMAT


@pytest.mark.parametrize("how", ["rows without settings", "older format in the metadata"])
def test_a_table_of_an_older_atls_is_refused(done, tmp_path, capsys, how):
    cfg, table = copy_of(done, tmp_path, SMALL)
    rows, meta = read_table(table), read_metadata(table)
    if how == "rows without settings":
        rows, meta = [{k: v for k, v in r.items() if k not in ("settings", "retry")} for r in rows], {
            k: v for k, v in meta.items() if k != "table_format"}
    else:
        meta["table_format"] = 1
    write_table(table, rows, meta)
    capsys.readouterr()
    assert resume(cfg, tmp_path) == 2
    err = capsys.readouterr().err
    assert str(table) in err and "older version of atls" in err and "--force" in err and "--out" in err
    if how == "older format in the metadata":  # what the message says works
        assert main(["sweep", str(cfg), "--out", str(tmp_path / "out"), "--no-progress", "--force", "--limit", "1",
                     "--workers", "1"]) == 0


# --- defect 5: a killed sweep keeps what finished ------------------------------------------------


@pytest.mark.slow
def test_sigkill_keeps_every_run_finished_two_seconds_before(plugin, tmp_path):
    marks = tmp_path / "marks.txt"
    cfg = config(tmp_path, '[sweep]\nrun = "filter_noise"\nseeds = 200\nscaler = ["sweep_faults_plugin:Marked"]\n')
    env = dict(os.environ, ATLS_TEST_MARKS=str(marks))
    proc = subprocess.Popen([sys.executable, "-m", "atls.cli", "sweep", str(cfg), "--out", "out", "--workers", "1",
                             "--no-progress"], cwd=tmp_path, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)

    def starts() -> list[float]:
        return [float(x) for x in marks.read_text().split()] if marks.exists() else []

    try:
        t0 = time.monotonic()
        while not (len(starts()) >= 6 and time.time() - starts()[0] >= 3.5):  # the old throttle: ~9 s
            assert proc.poll() is None and time.monotonic() - t0 < 120, proc.stderr.read() if proc.poll() else ""
            time.sleep(0.05)
    finally:
        killed_at = time.time()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    s = starts()
    # one worker: run i's row was sent back before run i + 1 started
    finished = sum(1 for nxt in s[1:] if nxt < killed_at - 2.0)
    assert finished >= 3
    rows = read_table(tmp_path / "out" / "tiny" / "runs.parquet")
    assert len(rows) >= finished, (len(rows), finished, len(s))
    assert all(r["status"] == "ok" for r in rows)


def test_rewriting_a_4200_row_table_is_cheap(done, tmp_path):
    """The paper's sweep has 4200 runs: its table is rewritten in well under the write cap."""
    rows = read_table(done / "out" / "tiny" / "runs.parquet")
    big = [dict(rows[i % len(rows)], run_id=f"r{i}") for i in range(4200)]
    write_table(tmp_path / "warm.parquet", big[:10])
    t = time.perf_counter()
    write_table(tmp_path / "big.parquet", big, {"table_format": TABLE_FORMAT})
    cost = time.perf_counter() - t
    assert pq.read_metadata(tmp_path / "big.parquet").num_rows == 4200
    assert cost < 0.5 * WRITE_CAP_S


# --- defect 3: a run that exits or kills its worker ------------------------------------------------


@pytest.mark.slow
def test_exit_and_a_killed_worker_fail_only_their_own_runs(plugin, tmp_path, capsys):
    """sys.exit(5) in sample() is that run's failed row; a scaler that kills its worker fails its own
    runs only: the innocent runs in flight beside it give their rows; --resume runs nothing again."""
    text = ('[sweep]\nrun = "filter_noise"\nseeds = 1\n'
            'scaler = ["sweep_faults_plugin:Kills", "none", "sweep_faults_plugin:Exits", "atls"]\n')
    cfg = config(tmp_path, text, name="faulty")
    base = ["sweep", str(cfg), "--out", str(tmp_path / "out"), "--workers", "2", "--no-progress"]
    assert main(base) == 3
    rows = {r["scaler"]: r for r in read_table(tmp_path / "out" / "faulty" / "runs.parquet")}
    assert len(rows) == 4
    assert rows["none"]["status"] == rows["atls"]["status"] == "ok"
    assert rows["sweep_faults_plugin:Exits"]["status"] == "failed" and "SystemExit" in rows[
        "sweep_faults_plugin:Exits"]["error"]
    killed = rows["sweep_faults_plugin:Kills"]
    assert killed["status"] == "failed" and killed["error"] == "the worker process died while running it"
    assert not killed["retry"]
    capsys.readouterr()
    assert main(base + ["--resume"]) == 3
    assert "0 to run now" in capsys.readouterr().out


# --- defect 6: a script without `if __name__ == "__main__":` ---------------------------------------


SCRIPT = '''
from atls import api
res = api.sweep({cfg!r}, out={out!r}, workers={workers}, force=True)
print("sweep", len(res.rows), res.failed)
lb = api.bench({{"suite": {{"name": "s", "experiments": ["planar_2r_too_fast"], "scalers": ["none", "atls"],
                "seeds": 1, "overrides": {{"experiment.duration": 0.3}}}}}}, out={out!r}, workers={workers},
               force=True, recording=False)
print("bench", lb.failed_runs, [r["rank"] for r in lb.ranking])
'''


def script(tmp_path: Path, workers: int) -> str:
    cfg = config(tmp_path, '[sweep]\nrun = "filter_noise"\nseeds = 1\nscaler = ["none", "atls"]\n')
    return SCRIPT.format(cfg=str(cfg), out=str(tmp_path / "out"), workers=workers)


@pytest.mark.slow
@pytest.mark.parametrize("how", ["file", "stdin"])
def test_unguarded_script_runs_in_process(tmp_path, how):
    code = script(tmp_path, 1 if how == "file" else 2)
    if how == "file":
        (tmp_path / "go.py").write_text(code)
        done = subprocess.run([sys.executable, "go.py"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    else:
        done = subprocess.run([sys.executable, "-"], input=code, cwd=tmp_path, capture_output=True, text=True,
                              timeout=300)
    assert done.returncode == 0, done.stderr
    assert "bootstrapping" not in done.stderr and "FileNotFoundError" not in done.stderr
    assert "sweep 2 0" in done.stdout
    assert "bench 0 [1, 2]" in done.stdout  # the runs ran: a ranking, not every scaler at rank 1
    assert "differ from the table" not in done.stderr
    if how == "stdin":  # the workers asked for cannot start: said once per call, in one line
        assert done.stderr.count("cannot start; the runs go one at a time in this process") == 2


def test_unguarded_script_with_workers_is_refused_before_any_run(tmp_path):
    (tmp_path / "go.py").write_text(script(tmp_path, 2))
    done = subprocess.run([sys.executable, "go.py"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 1
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("atls.core.errors.UsageError: atls.api.sweep: workers: ")
    assert 'if __name__ == "__main__":' in last and "workers=1" in last and "go.py, line 3" in last
    assert not (tmp_path / "out" / "tiny" / "runs.parquet").exists()


def test_guarded_calls_are_not_refused():
    """This process's main module (pytest's) starts the tests under its guard: a pool may start."""
    from atls.sweep.local import main_module_problem

    assert main_module_problem() is None


# --- defect 8: absurd grids, bad gains ----------------------------------------------------------------


def test_an_absurd_grid_is_refused_before_it_is_built(tmp_path):
    t = time.perf_counter()
    with pytest.raises(ConfigError) as ei:
        sw.load_sweep(config(tmp_path, '[sweep]\nrun = "filter_noise"\nseeds = 10000000\n', name="huge"))
    assert ei.value.key == "sweep.seeds" and "10000000" in ei.value.message
    with pytest.raises(ConfigError) as ei:
        sw.load_sweep(config(tmp_path, '[sweep]\nrun = "filter_noise"\nseeds = 2000\n[[sweep.also]]\n'
                             f"kp_scale = {[1.0 + i for i in range(100)]}\n", name="wide"))
    assert ei.value.key == "sweep.also[0].seeds" and "202000 runs" in ei.value.message  # 2000 + 2000 x 100
    assert time.perf_counter() - t < 5.0


def test_a_sweep_warns_once_per_variant_of_bad_gains(tmp_path):
    from atls.sweep.runner import _warn_gains

    s = sw.load_sweep(config(tmp_path, '[sweep]\nrun = "filter_noise"\nseeds = 2\nscaler = ["none", "atls"]\n'
                             "kv_scale = [1.0, 0.5, 1e3]\n", name="gains"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _warn_gains(sw.Job.of(s), list(s.points))
    msgs = [str(w.message) for w in caught if issubclass(w.category, GainWarning)]
    assert len(msgs) == 1 and len(caught) == 1, [str(w.message) for w in caught]
    assert "sweep.kv_scale = 1000" in msgs[0] and "unstable" in msgs[0] and "\n" not in msgs[0]


def test_gain_warning_is_one_line_before_the_runs(tmp_path, capsys):
    cfg = config(tmp_path, '[sweep]\nrun = "filter_noise"\nseeds = 1\nkv_scale = [1e3]\n', name="g1")
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "o"), "--workers", "1", "--no-progress"]) in (0, 3)
    err = capsys.readouterr().err.splitlines()
    warned = [ln for ln in err if ln.startswith("atls: warning:") and "sweep.kv_scale = 1000" in ln]
    assert len(warned) == 1


def test_a_factor_beyond_a_thousandfold_is_refused_naming_its_key(tmp_path, capsys):
    cfg = config(tmp_path, '[sweep]\nrun = "filter_noise"\nseeds = 1\nkv_scale = [1.0, 1e6]\n', name="huge")
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "sweep.kv_scale: every value must be <= 1000" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()
