"""`atls sweep`: the [sweep] section, determinism across backends and worker counts,
resume, failures, the table, statistics and plots (tiny sweeps of 0.5-s runs)."""

from __future__ import annotations

from pathlib import Path

import json
import math
import sys

import pytest
from conftest import PLAIN_SCALER, plugin_module

from atls.cli import main
from atls.core.errors import ConfigError
from atls.experiment.config import load_experiment
from atls import sweep as sw

REPO_ROOT = Path(__file__).resolve().parents[1]

PAPER_TEXT = (REPO_ROOT / "experiments" / "paper_cartesian.toml").read_text()

TINY_SWEEP = """
[sweep]
run = "filter_noise"
seeds = 2
noise_scale = [1.0, 2.0]
scaler = ["none", "atls"]

# torque bounds a tenth of the paper's: the filter acts within the first 0.5 s
[[sweep.also]]
seeds = [5, 1]
noise_scale = [1.0]
mass_scale = [0.8]
tau_scale = [0.1]
"""
TINY_RUNS = 2 * 2 * 2 + 2 * 2


def config(tmp_path, sweep_text=TINY_SWEEP, duration=0.5, name="tiny", extra=None):
    text = PAPER_TEXT.replace("duration = 14.0", f"duration = {duration}").replace(
        'name = "paper_cartesian"', f'name = "{name}"')
    if extra:
        text = extra(text)
    p = tmp_path / f"{name}.toml"
    p.write_text(text + sweep_text)
    return p


def comparable(rows):
    """A table without the columns that depend on the machine (wall time, real-time factor)."""
    return [{k: v for k, v in r.items() if k not in sw.TIMING_COLUMNS} for r in rows]


def run_tiny(tmp_path, out, **kw):
    cfg = config(tmp_path)
    s = sw.load_sweep(cfg)
    res = sw.run_sweep(s, out, progress=False, report=False, **kw)
    return s, res


# --- the [sweep] section ------------------------------------------------------------


def test_grid_points_seeds_outermost_and_deduplicated(tmp_path):
    s = sw.load_sweep(config(tmp_path))
    assert len(s.points) == TINY_RUNS
    assert len({p["run_id"] for p in s.points}) == TINY_RUNS
    ranks = [p["_seed_rank"] for p in s.points]
    assert ranks == sorted(ranks)  # every cell's first seed before any second seed
    assert s.varied == ("scaler", "noise_scale", "mass_scale", "tau_scale")
    assert {p["seed"] for p in s.points} == {1, 2, 5}
    assert len(s.limited(1).points) == TINY_RUNS // 2
    # no noise: one run per cell, whatever the seed count
    s0 = sw.load_sweep(config(tmp_path, "[sweep]\nseeds = 4\nnoise_scale = [0.0, 1.0]\n", name="z"))
    assert sorted((p["noise_scale"], p["seed"]) for p in s0.points) == [(0.0, None), (1.0, 1), (1.0, 2), (1.0, 3), (1.0, 4)]


def test_default_template_is_first_noisy_run(tmp_path):
    s = sw.load_sweep(config(tmp_path, "[sweep]\nseeds = [3, 4]\n", name="d"))
    assert s.base.name == "filter_noise" and [p["scaler"] for p in s.points] == ["atls", "atls"]
    assert [p["seed"] for p in s.points] == [3, 4]


BAD = [
    ("unknown parameter", "[sweep]\nnoise_amp = [1.0]\n", "sweep.noise_amp"),
    ("empty list", "[sweep]\nnoise_scale = []\n", "sweep.noise_scale"),
    ("empty seeds", "[sweep]\nseeds = []\n", "sweep.seeds"),
    ("zero seeds", "[sweep]\nseeds = 0\n", "sweep.seeds"),
    ("negative seed", "[sweep]\nseeds = [1, -2]\n", "sweep.seeds"),
    ("seed twice", "[sweep]\nseeds = [1, 1]\n", "sweep.seeds"),
    ("unknown scaler", '[sweep]\nscaler = ["atls", "magic"]\n', "sweep.scaler"),
    ("duplicate value", "[sweep]\nmass_scale = [1.0, 1.0]\n", "sweep.mass_scale"),
    ("zero scale", "[sweep]\ntau_scale = [0.0]\n", "sweep.tau_scale"),
    ("negative noise", "[sweep]\nnoise_scale = [-1.0]\n", "sweep.noise_scale"),
    ("not a number", '[sweep]\nkp_scale = ["big"]\n', "sweep.kp_scale"),
    ("unknown run", '[sweep]\nrun = "nope"\n', "sweep.run"),
    ("bad also key", "[sweep]\nseeds = 2\n[[sweep.also]]\nmas_scale = [0.8]\n", "sweep.also[0].mas_scale"),
    ("bad also value", "[sweep]\nseeds = 2\n[[sweep.also]]\nmass_scale = []\n", "sweep.also[0].mass_scale"),
    ("bad option", "[sweep]\nseeds = 2\n[sweep.options.atls]\nspeed = 1.0\n", "sweep.options.atls.speed"),
    ("option of unknown scaler", "[sweep]\nseeds = 2\n[sweep.options.magic]\n", "sweep.options.magic"),
    ("seeds without noise", '[sweep]\nrun = "filter"\nseeds = 3\n', "sweep.seeds"),
    ("bad base noise", '[sweep]\nnoise = { q_pp = -1.0 }\n', "sweep.noise.q_pp"),
]


@pytest.mark.parametrize("desc,text,key", BAD, ids=[b[0] for b in BAD])
def test_invalid_sweep_is_a_config_error(tmp_path, capsys, desc, text, key):
    cfg = config(tmp_path, text, name="bad")
    with pytest.raises(ConfigError) as ei:
        sw.parse_sweep(load_experiment(cfg))
    assert ei.value.key == key
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"{key}:" in err and "Traceback" not in err and err.count("\n") == 1


def test_config_without_sweep_section(tmp_path, capsys):
    assert main(["sweep", str(config(tmp_path, "", name="nosweep")), "--out", str(tmp_path / "o")]) == 2
    assert "sweep: missing section" in capsys.readouterr().err


def test_ray_backend_without_ray_says_how_to_install(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    assert main(["sweep", str(config(tmp_path)), "--backend", "ray", "--out", str(tmp_path / "o")]) == 2
    assert "pip install -e '.[ray]'" in capsys.readouterr().err


# --- determinism: 1 worker, 2 workers, Ray, any order -----------------------------------


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("one")
    s, res = run_tiny(tmp, tmp / "out", workers=1)
    return s, res


def test_same_table_with_1_and_2_workers(one_worker, tmp_path):
    s, one = one_worker
    assert one.new_runs == TINY_RUNS and len(one.rows) == TINY_RUNS
    assert all(r["status"] == "ok" for r in one.rows), [r["error"] for r in one.rows]
    _, two = run_tiny(tmp_path, tmp_path / "out", workers=2)
    a, b = comparable(sw.read_table(one.table)), comparable(sw.read_table(two.table))
    assert a == b
    # the runs differ where they should: seeds, amplitudes and the filter under tight limits
    e = {(r["scaler"], r["noise_scale"], r["tau_scale"], r["seed"]): r["e_max"] for r in a}
    assert e[("atls", 1.0, 1.0, 1)] != e[("atls", 1.0, 1.0, 2)] != e[("atls", 2.0, 1.0, 2)]
    assert e[("atls", 1.0, 0.1, 1)] != e[("none", 1.0, 0.1, 1)]


def test_order_does_not_matter(one_worker):
    """The points run in reverse order in this process give the same rows."""
    s, one = one_worker
    from atls.sweep import worker

    job = sw.Job.of(s)
    worker.forget_prepared()
    rows = {r["run_id"]: r for r in (sw.execute(job, p) for p in reversed(s.points))}
    assert comparable([rows[p["run_id"]] for p in s.points]) == comparable(sw.read_table(one.table))


def test_same_table_on_a_local_ray_instance(one_worker, tmp_path):
    pytest.importorskip("ray", reason="Ray is not installed (pip install -e '.[ray]'; .ci/run installs it)")
    s, one = one_worker
    _, ray_res = run_tiny(tmp_path, tmp_path / "out", workers=2, backend="ray")
    assert ray_res.new_runs == TINY_RUNS
    assert comparable(sw.read_table(ray_res.table)) == comparable(sw.read_table(one.table))


def test_sweep_run_equals_the_plain_run(one_worker):
    """Seed 1 at the template's amplitude, atls, no mismatch: the config's own filter_noise run."""
    from atls.experiment.prepare import prepare
    from atls.experiment.run import run

    s, one = one_worker
    row = next(r for r in one.rows if r["scaler"] == "atls" and r["seed"] == 1 and r["noise_scale"] == 1.0
               and r["mass_scale"] == 1.0 and r["tau_scale"] == 1.0)
    plain = run(prepare(s.experiment), s.experiment.run("filter_noise"))
    for k in ("e_max", "e_max_measured", "torque_saturation_s", "velocity_saturation_s"):
        assert row[k] == getattr(plain.metrics, k)


# --- outputs: table, stats, plots, resume, failures ----------------------------------------


def test_outputs_stats_and_plots(one_worker):
    s, one = one_worker
    d = one.out_dir
    assert one.table.name == "runs.parquet"
    names = {p.name for p in one.files}
    assert {"runs.parquet", "stats.json", "e_max_vs_noise.png", "t_complete.png", "e_max_vs_mass_scale.png",
            "e_max_vs_tau_scale.png"} <= names
    for p in one.files:
        assert p.stat().st_size > 0
    stats = json.loads((d / "stats.json").read_text())
    assert stats["runs_planned"] == stats["runs_done"] == TINY_RUNS and stats["runs_failed"] == 0
    groups = stats["groups"]
    assert len(groups) == 2 * (2 + 1)  # per scaler: 2 noise amplitudes + the mismatch cell
    g = next(g for g in groups if g["scaler"] == "atls" and g["params"]["noise_scale"] == 2.0)
    assert g["runs"] == 2 and g["failures"] == 0
    vals = sorted(r["e_max"] for r in one.rows if r["scaler"] == "atls" and r["noise_scale"] == 2.0
                  and r["tau_scale"] == 1.0)
    assert g["e_max"]["worst"] == vals[-1] and g["e_max"]["median"] == pytest.approx(sum(vals) / 2)
    assert vals[0] <= g["e_max"]["p5"] <= g["e_max"]["p95"] <= vals[-1]
    for m in ("e_max_measured", "t_complete", "torque_saturation_s", "velocity_saturation_s"):
        assert set(g[m]) >= {"median", "p5", "p95", "worst"}
    assert g["t_complete"]["incomplete"] == 2  # 0.5 s: r has not reached the end
    table = sw.format_stats(stats)
    for h in ("e_max [m] (true q)", "e_max [m] (measured q)", "t_complete [s]", "median", "p5", "p95", "worst",
              "fail"):
        assert h in table
    # the swept parameters and the seed are columns of the table
    row = one.rows[0]
    for k in ("seed", "scaler", "noise_scale", "q_pp", "qdot_pp", "mass_scale", "tau_scale", "kp_scale",
              "status", "error", "e_max", "e_max_measured", "t_complete", "torque_saturation_s",
              "velocity_saturation_s", "wall_s", "realtime_factor"):
        assert k in row


def test_resume_runs_only_what_is_missing(tmp_path, capsys):
    cfg = config(tmp_path)
    out = tmp_path / "out"
    base = ["sweep", str(cfg), "--out", str(out), "--workers", "2", "--no-progress"]
    assert main(base + ["--limit", "5"]) == 0
    table = out / "tiny" / "runs.parquet"
    first = sw.read_table(table)
    assert len(first) == 5
    capsys.readouterr()
    assert main(base) == 1  # outputs exist: neither --resume nor --force
    assert "--resume" in capsys.readouterr().err
    assert main(base + ["--resume"]) == 0
    out_text = capsys.readouterr().out
    assert f"{TINY_RUNS} runs (5 done before, {TINY_RUNS - 5} to run now)" in out_text
    rows = sw.read_table(table)
    assert len(rows) == TINY_RUNS
    by = {r["run_id"]: r for r in rows}
    for r in first:  # kept as they were, timings included
        assert by[r["run_id"]] == r
    assert main(base + ["--resume"]) == 0  # nothing missing
    assert "0 to run now" in capsys.readouterr().out
    # a changed base experiment cannot be resumed into the same table
    cfg.write_text(cfg.read_text().replace("kv = [60.0, 60.0]", "kv = [61.0, 61.0]"))
    assert main(base + ["--resume"]) == 2
    assert "different experiment" in capsys.readouterr().err
    assert main(base + ["--force", "--limit", "2"]) == 0
    assert len(sw.read_table(table)) == 2


NAN_PLUGIN = '''
"""A scaler of one's own whose path motion turns to NaN halfway: a run with non-finite figures."""
import math
''' + PLAIN_SCALER + '''

class Nan(Plain):
    name = "nan"

    def sample(self, k, t, q, qdot):
        x, xdot, xddot = self.timelaw.evaluate(t)
        return PathSample(math.nan if k >= 100 else x, xdot, xddot, x, xdot)
'''


@pytest.fixture
def nan_scaler(tmp_path):
    with plugin_module(tmp_path, "sweep_nan_plugin", NAN_PLUGIN):
        yield "sweep_nan_plugin:Nan"


def test_failed_runs_are_recorded_and_the_sweep_goes_on(tmp_path, nan_scaler):
    text = f'[sweep]\nseeds = 2\nscaler = ["none", "{nan_scaler}"]\n'
    s = sw.load_sweep(config(tmp_path, text, name="fails"))
    res = sw.run_sweep(s, tmp_path / "out", workers=2, progress=False, report=False)
    rows = sw.read_table(res.table)
    assert len(rows) == 4
    bad = [r for r in rows if r["scaler"] == nan_scaler]
    good = [r for r in rows if r["scaler"] == "none"]
    assert len(bad) == 2 and all(r["status"] == "failed" and "nan" in r["error"].lower() for r in bad), bad
    assert len(good) == 2 and all(r["status"] == "ok" and r["error"] is None for r in good)
    stats = res.stats
    assert stats["runs_failed"] == 2
    by_scaler = {g["scaler"]: g for g in stats["groups"]}
    assert by_scaler["none"]["failures"] == 0 and by_scaler[nan_scaler]["failures"] == 2
    assert by_scaler[nan_scaler]["e_max"]["n"] == 0


def test_an_exception_in_a_run_is_a_failed_row(tmp_path, monkeypatch):
    s = sw.load_sweep(config(tmp_path, "[sweep]\nseeds = 1\n", name="boom"))
    job = sw.Job.of(s)
    import atls.experiment.run

    atls_run_real = atls.experiment.run.run

    def boom(*a, **k):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(atls.experiment.run, "run", boom)
    row = sw.execute(job, s.points[0])
    assert row["status"] == "failed" and row["error"].startswith("RuntimeError: solver exploded")

    def nan_run(prepared, spec):
        import dataclasses

        from atls.experiment.run import RunResult

        real = atls_run_real(prepared, spec)
        metrics = dataclasses.replace(real.metrics, e_max=math.nan, e_max_measured=math.nan, finite=False)
        return RunResult(spec, real.log, metrics, 1.0, 1.0)

    monkeypatch.setattr(atls.experiment.run, "run", nan_run)
    row = sw.execute(job, s.points[0])
    assert row["status"] == "failed" and "non-finite e_max" in row["error"]


def test_table_reads_with_pandas(one_worker):
    """The Parquet table is the one format; pandas reads the same rows."""
    import pandas as pd

    _, one = one_worker
    df = pd.read_parquet(one.table)
    rows = sw.read_table(one.table)
    assert list(df.columns) == list(rows[0]) and len(df) == len(rows) == TINY_RUNS
    assert df["e_max"].tolist() == [r["e_max"] for r in rows]
    assert set(df["status"]) == {"ok"}


def test_warnings_of_a_run_go_into_its_row(tmp_path, monkeypatch):
    import warnings

    import atls.experiment.run

    s = sw.load_sweep(config(tmp_path, "[sweep]\nseeds = 1\n", name="warn"))
    job = sw.Job.of(s)
    real = atls.experiment.run.run

    def noisy(*a, **k):
        warnings.warn("divide by zero, say", RuntimeWarning, stacklevel=2)
        return real(*a, **k)

    monkeypatch.setattr(atls.experiment.run, "run", noisy)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # nothing escapes to the terminal
        row = sw.execute(job, s.points[0])
    assert row["status"] == "ok" and "RuntimeWarning: divide by zero, say" in row["warnings"]


# --- what a user meets: --limit, the progress bar, exit statuses, refused variants ------------


def test_limit_draws_runs_spread_over_the_grid():
    """20 runs of the paper's 4200 reach every scaler and the mass-mismatch grid, not just the first cells."""
    from atls.sweep.runner import spread

    s = sw.load_sweep(REPO_ROOT / "experiments" / "paper_cartesian_sweep.toml")
    picked = spread(list(s.points), 20)
    assert len(picked) == 20 and len({p["run_id"] for p in picked}) == 20
    assert {p["scaler"] for p in picked} == set(s.experiment.raw["sweep"]["scaler"])
    assert {p["mass_scale"] for p in picked} == {0.8, 1.0, 1.2}
    assert {p["noise_scale"] for p in picked} == {0.5, 1.0, 2.0, 4.0}
    assert all(p["_seed_rank"] == 0 for p in picked)  # the first seed of every cell first
    assert spread(list(s.points), None) == list(s.points)


def test_progress_counts_the_runs_of_this_invocation(tmp_path, capsys):
    cfg = config(tmp_path)
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "o"), "--workers", "2", "--limit", "3"]) == 0
    err = capsys.readouterr().err
    assert "3/3" in err and f"/{TINY_RUNS}" not in err


def test_failed_runs_give_exit_status_3(tmp_path, capsys, nan_scaler):
    cfg = config(tmp_path, f'[sweep]\nseeds = 1\nscaler = ["none", "{nan_scaler}"]\n', name="fails3")
    assert main(["sweep", str(cfg), "--out", str(tmp_path / "o"), "--workers", "2", "--no-progress"]) == 3
    assert (tmp_path / "o" / "fails3" / "stats.json").exists()  # the table and statistics are still written


def test_a_variant_the_config_check_refuses_is_a_failed_row(tmp_path):
    """The 2R arm at a tenth of its torques cannot hold itself against gravity: the config check says so."""
    text = (REPO_ROOT / "experiments" / "planar_2r_spline.toml").read_text().replace(
        "duration = ", "duration = 0.2  # ").replace('name = "planar_2r_spline"', 'name = "weak_arm"')
    p = tmp_path / "weak_arm.toml"
    p.write_text(text + '\n[sweep]\nrun = "filter"\ntau_scale = [1.0, 0.1]\n')
    res = sw.run_sweep(sw.load_sweep(p), tmp_path / "o", workers=1, progress=False, report=False)
    rows = {r["tau_scale"]: r for r in res.rows}
    assert rows[1.0]["status"] == "ok"
    assert rows[0.1]["status"] == "failed" and "refused by the config check" in rows[0.1]["error"]
    assert "cannot hold itself" in rows[0.1]["error"] and "robot.tau_max" in rows[0.1]["error"]
