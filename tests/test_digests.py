"""The proof that nothing changed: every logged array of every run of every built-in experiment, and
of ``atls compare`` with every built-in scaler on each, has the digest recorded in
tests/data/digests.json (by scripts/record_digests.py, from the commit before the package was moved
into sub-packages).  A refactoring, or a feature whose defaults must change no bit, keeps this test
passing; a mismatch lists every differing key with the run's recorded and new e_max.

The digests are of the default run path (compiled loop, lean cycle); the Python reference gives the
same bits (tests/test_plant_compiled.py), so the test passes under ``ATLS_PURE_PYTHON=1`` too, only
slower.  Only what was recorded is checked: an experiment, a scaler or a logged array added later is
not a change of a default."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
RECORDED = json.loads((REPO / "tests" / "data" / "digests.json").read_text(encoding="utf-8"))


def _recorder():
    """scripts/record_digests.py as a module: the test computes the digests as they were recorded."""
    spec = importlib.util.spec_from_file_location("record_digests", REPO / "scripts" / "record_digests.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


RECORDER = _recorder()


def _of(experiment: str, table: dict) -> dict:
    return {k: v for k, v in table.items() if k.startswith(f"{experiment}/")}


def _e_max(i: dict | None) -> str:
    if i is None:
        return "no such run"
    if "error" in i:
        return f"failed ({i['error']})"
    return f"{i['e_max']!r} ({i['plant_loop']} loop, {i['control_cycle']} cycle)"


def mismatches(recorded: dict[str, str], digests: dict[str, str], recorded_info: dict[str, dict],
               info: dict[str, dict]) -> list[str]:
    """One paragraph per run whose arrays differ from (or are missing against) the recording: every
    such key, with the run's recorded and new e_max; a compare entry that fails now or no longer fails."""
    out = []
    for run in sorted(recorded_info):
        was, now = recorded_info[run], info.get(run)
        keys = sorted(k for k in recorded if k.rsplit("/", 1)[0] == run and digests.get(k) != recorded[k])
        failed_then, failed_now = "error" in was, now is None or "error" in now
        if not keys and failed_then == failed_now:
            continue
        lines = [f"{run}: e_max recorded {_e_max(was)}, now {_e_max(now)}"]
        lines += [f"  {k}: {'missing' if k not in digests else 'differs'}" for k in keys]
        out.append("\n".join(lines))
    return out


def test_recording_covers_every_run_and_array():
    """Each recorded run has a digest of every array of the log's record, and nothing failed."""
    assert RECORDED["format"] == RECORDER.FORMAT
    per_run = {run: {k.rsplit("/", 1)[1] for k in RECORDED["digests"] if k.rsplit("/", 1)[0] == run}
               for run in RECORDED["runs"]}
    arrays = set.union(*per_run.values())
    assert {"t", "x", "q", "tau", "infeasible", "infeasible_column", "vel_clipped"} <= arrays
    assert all(names == arrays for names in per_run.values())
    assert all("error" not in i for i in RECORDED["runs"].values())
    compared = {run.split("/")[2] for run in RECORDED["runs"] if run.split("/")[1] == "compare"}
    assert compared == set(RECORDED["scalers"]) >= {"none", "atls", "toppra"}
    assert {run.split("/")[0] for run in RECORDED["runs"]} == set(RECORDED["experiments"])


def test_digest_sees_dtype_shape_and_every_bit():
    """The digest tells apart what a bit-for-bit proof must: dtype, shape, -0.0, a NaN's payload."""
    a = np.arange(6, dtype=np.float64)
    digest = RECORDER.array_digest
    assert digest(a) == digest(a.copy())
    assert digest(a) != digest(a.reshape(2, 3))
    assert digest(a) != digest(a.view(np.int64))
    assert digest(np.zeros(3)) != digest(-np.zeros(3))
    nan = np.full(2, np.nan)
    other_nan = (nan.view(np.uint64) | np.uint64(1)).view(np.float64)
    assert digest(nan) != digest(other_nan)
    column = np.arange(12.0).reshape(4, 3)[:, 1]  # a strided view digests as its contiguous copy
    assert digest(column) == digest(np.array([1.0, 4.0, 7.0, 10.0]))


def test_a_mismatch_names_every_key_and_both_e_max():
    run = "paper_cartesian/run/filter"
    recorded = {f"{run}/x": "a", f"{run}/q": "b", f"{run}/t": "c"}
    new = {f"{run}/x": "A", f"{run}/t": "c"}
    was = {run: {"plant_loop": "C", "control_cycle": "C", "e_max": 0.25, "length": 3}}
    now = {run: {"plant_loop": "C", "control_cycle": "C", "e_max": 0.5, "length": 3}}
    (text,) = mismatches(recorded, new, was, now)
    assert text.splitlines() == [f"{run}: e_max recorded 0.25 (C loop, C cycle), now 0.5 (C loop, C cycle)",
                                 f"  {run}/q: missing", f"  {run}/x: differs"]
    assert mismatches(recorded, recorded, was, was) == []


@pytest.mark.slow
@pytest.mark.parametrize("experiment", RECORDED["experiments"])
def test_every_logged_array_is_unchanged(experiment):
    digests, info = RECORDER.experiment_digests(experiment, RECORDED["scalers"])
    problems = mismatches(_of(experiment, RECORDED["digests"]), digests, _of(experiment, RECORDED["runs"]), info)
    assert not problems, (f"{experiment}: logged arrays differ from tests/data/digests.json (recorded at "
                          f"{RECORDED['source']['commit']} with {RECORDED['versions']}):\n" + "\n".join(problems))
