"""`atls run` outputs: table, summary.json schema, refusal to overwrite, --force, atomic writes."""

from __future__ import annotations

from pathlib import Path

import json

import pytest

from atls.cli import main

REPO_ROOT = Path(__file__).resolve().parents[1]


PAPER_TEXT = (REPO_ROOT / "experiments" / "paper_cartesian.toml").read_text()


def short_config(tmp_path, duration=0.5, name="short"):
    text = PAPER_TEXT.replace("duration = 14.0", f"duration = {duration}").replace(
        'name = "paper_cartesian"', f'name = "{name}"')
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return p


def test_run_prints_table_and_writes_summary(tmp_path, capsys):
    cfg = short_config(tmp_path)
    out = tmp_path / "runs"
    assert main(["run", str(cfg), "--out", str(out), "--no-figures", "--no-recording"]) == 0
    text = capsys.readouterr().out
    assert "== short ==" in text
    for col in ("e_max", "e_max meas", "t_complete", "tau sat [s]", "qdot sat [s]", "tau excess",
                "qdot_d excess", "wall [s]", "RTF"):
        assert col in text
    for name in ("no_filter", "filter", "filter_noise", "no_filter_noise"):
        assert name in text
    summary = json.loads((out / "short" / "summary.json").read_text())
    assert summary["experiment"] == "short"
    assert len(summary["runs"]) == 4
    for r in summary["runs"]:
        for key in ("name", "scaler", "noise", "e_max", "e_max_measured", "t_complete",
                    "torque_saturation_s", "velocity_saturation_s", "wall_s", "realtime_factor"):
            assert key in r
        assert r["e_max"] >= 0 and r["wall_s"] > 0 and r["realtime_factor"] > 0
    noisy = {r["name"]: r for r in summary["runs"]}["filter_noise"]
    assert noisy["noise"]["q_pp"] == 0.02 and noisy["noise"]["qdot_pp"] == 0.08
    assert {r["name"]: r for r in summary["runs"]}["filter"]["noise"] is None
    # r has not reached the end in 0.5 s: no completion time
    assert all(r["t_complete"] is None for r in summary["runs"])


def test_refuses_to_overwrite_unless_forced(tmp_path, capsys):
    cfg = short_config(tmp_path, duration=0.05)
    out = tmp_path / "runs"
    args = ["run", str(cfg), "--out", str(out), "--no-figures", "--no-recording"]
    assert main(args) == 0
    summary = out / "short" / "summary.json"
    before = summary.read_text()
    summary.write_text(before.replace('"short"', '"short-marked"', 1))
    marked = summary.read_text()
    assert main(args) == 1
    assert "--force" in capsys.readouterr().err
    assert summary.read_text() == marked  # untouched
    assert main(args + ["--force"]) == 0
    assert json.loads(summary.read_text())["experiment"] == "short"
    assert not [p for p in (out / "short").iterdir() if p.name.endswith(".tmp")]


def test_crash_leaves_no_half_written_file(tmp_path, monkeypatch):
    from atls.outputs import atomic

    target = tmp_path / "x.json"
    atomic.write_json(target, {"a": 1})

    class Boom(Exception):
        pass

    with pytest.raises(Boom):
        with atomic.atomic_path(target) as tmp:
            tmp.write_text('{"half')
            raise Boom
    assert json.loads(target.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]


def test_demo_prints_a_step_response(capsys):
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    assert "reached x = r, xdot = 0 after" in out


def test_demo_bad_argument(capsys):
    assert main(["demo", "--T", "-1"]) == 2
    assert "--T: must be" in capsys.readouterr().err


def test_out_that_is_a_file_is_a_clear_error(tmp_path, capsys):
    cfg = short_config(tmp_path, duration=0.05)
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    rc = main(["run", str(cfg), "--out", str(blocker), "--no-figures", "--no-recording"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "afile" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_existing_outputs_of_a_later_config_stop_everything_before_any_run(tmp_path, capsys):
    a = short_config(tmp_path, duration=0.05, name="first")
    b = short_config(tmp_path, duration=0.05, name="second")
    out = tmp_path / "runs"
    assert main(["run", str(b), "--out", str(out), "--no-figures", "--no-recording"]) == 0
    assert main(["run", str(a), str(b), "--out", str(out), "--no-figures", "--no-recording"]) == 1
    assert not (out / "first").exists()  # nothing of the first config ran or was written


@pytest.mark.parametrize("args", [["--r", "nan"], ["--u-min", "1"], ["--u-max", "-1"], ["--v-max", "0"],
                                  ["--every", "nan"], ["--r", "inf"]])
def test_demo_rejects_bad_options(capsys, args):
    assert main(["demo", *args]) == 2
    err = capsys.readouterr().err
    assert args[0] in err and len(err.strip().splitlines()) == 1


def test_every_option_of_every_command_says_what_it_does_and_its_default():
    import argparse

    from atls.cli import _parser

    parser = _parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, cmd in sub.choices.items():
        for action in cmd._actions:
            if isinstance(action, argparse._HelpAction) or not action.option_strings:
                continue
            assert action.help, (name, action.option_strings)
            assert "default" in action.help, (name, action.option_strings, action.help)


def test_version_and_a_closed_pipe(tmp_path):
    import subprocess
    import sys

    from atls import __version__

    out = subprocess.run([sys.executable, "-m", "atls.cli", "--version"], capture_output=True, text=True)
    assert out.stdout.strip() == f"atls {__version__}" and __version__ != "unknown"
    piped = subprocess.run(f"{sys.executable} -m atls.cli demo --every 0.001 | head -3", shell=True,
                           capture_output=True, text=True, cwd=tmp_path)
    assert len(piped.stdout.splitlines()) == 3 and "Traceback" not in piped.stderr, piped.stderr
