"""Every public function of :mod:`atls.api` given bad arguments: each kind of mistake (wrong type,
unknown name, empty, zero or negative counts) is an atls error (exit 2 in the command) whose
message names the function and the argument, never a KeyError, TypeError or AttributeError."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from atls import api
from atls.experiment.spec import RunSpec
from atls.core.errors import AtlsError, ConfigError, UsageError
from atls.core.registry import UnknownName


@pytest.fixture(scope="module")
def ctx():
    """A short experiment, prepared, with one run done (0.05 s of the 2R arm)."""
    e = api.load("planar_2r_spline", {"experiment.duration": 0.05})
    with pytest.warns(UserWarning, match="ends before the time-law does"):
        p = api.prepare(e)
    return SimpleNamespace(e=e, p=p, r=api.run(p, "filter"))


# (id, call, error class, words of the message); UsageError's message starts "atls.api.<fn>: <arg>: "
CASES = [
    ("load-none", lambda c: api.load(None), UsageError, "atls.api.load: source: must be a built-in"),
    ("load-int", lambda c: api.load(42), UsageError, "atls.api.load: source: must be a built-in"),
    ("load-empty", lambda c: api.load(""), UsageError, "atls.api.load: source: must not be empty"),
    ("load-unknown", lambda c: api.load("nosuch"), ConfigError, "nosuch: no such config file, nor a built-in"),
    ("load-changes-type", lambda c: api.load("planar_2r_spline", 5), UsageError, "atls.api.load: changes: must be a"),
    ("load-changes-key", lambda c: api.load("planar_2r_spline", {5: 1}), UsageError,
     "atls.api.load: changes: keys must be dotted keys"),
    ("override-not-experiment", lambda c: api.override("planar_2r_spline", {}), UsageError,
     "atls.api.override: experiment: must be an Experiment"),
    ("override-changes-type", lambda c: api.override(c.e, [("a", 1)]), UsageError,
     "atls.api.override: changes: must be a mapping"),
    ("override-empty-key", lambda c: api.override(c.e, {"": 1}), UsageError, "atls.api.override: changes: keys"),
    ("override-list-no-entry", lambda c: api.override(c.e, {"run.scaler": "none"}), ConfigError,
     "run.scaler: cannot override: run is a list of tables; choose one, like run[1].scaler"),
    ("override-index-out-of-range", lambda c: api.override(c.e, {"run[9]": {"name": "x"}}), ConfigError,
     "run[9]: cannot override: no entry [9]"),
    ("override-index-deep", lambda c: api.override(c.e, {"run[9].scaler": "none"}), ConfigError,
     "cannot override: no entry [9]"),
    ("override-index-into-table", lambda c: api.override(c.e, {"experiment[0]": 1}), ConfigError,
     "experiment[0]: cannot override: experiment is not a list"),
    ("override-unknown-run", lambda c: api.override(c.e, {"run[nosuch].scaler": "none"}), ConfigError,
     "cannot override: no table named 'nosuch'"),
    ("override-bad-value", lambda c: api.override(c.e, {"run[filter].scaler": "nosuch"}), ConfigError,
     "run[1].scaler: unknown scaler 'nosuch'"),
    ("prepare-none", lambda c: api.prepare(None), UsageError, "atls.api.prepare: experiment: must be"),
    ("prepare-flag", lambda c: api.prepare(c.e, build_scalers="no"), UsageError,
     "atls.api.prepare: build_scalers: must be True or False"),
    ("run-unknown-spec", lambda c: api.run(c.p, "nosuch"), UsageError,
     "atls.api.run: spec: no run named 'nosuch' in planar_2r_spline; its runs: no_filter, filter, filter_noise"),
    ("run-int-spec", lambda c: api.run(c.p, 5), UsageError, "atls.api.run: spec: must be a run's name or a RunSpec"),
    ("run-empty-spec", lambda c: api.run(c.p, ""), UsageError, "atls.api.run: spec: no run named ''"),
    ("run-spec-unknown-scaler", lambda c: api.run(c.p, RunSpec("x", "nosuch", {})), UsageError,
     "atls.api.run: spec: x: unknown scaler 'nosuch'"),
    ("run-spec-bad-option", lambda c: api.run(c.p, RunSpec("x", "atls", {"torque_margin": 2.0})), UsageError,
     "atls.api.run: spec: x: options.torque_margin:"),
    ("run-target-int", lambda c: api.run(42), UsageError, "atls.api.run: target: must be a Prepared"),
    ("run_all-target-none", lambda c: api.run_all(None), UsageError, "atls.api.run_all: target: must be a Prepared"),
    ("figures-not-prepared", lambda c: api.figures(c.e, [c.r]), UsageError,
     "atls.api.figures: prepared: must be a Prepared"),
    ("figures-empty", lambda c: api.figures(c.p, []), UsageError, "atls.api.figures: results: must not be empty"),
    ("figures-wrong-item", lambda c: api.figures(c.p, [c.r, 3]), UsageError,
     "atls.api.figures: results: every item must be a RunResult"),
    ("record-empty", lambda c: api.record(c.p, [], "x.rrd"), UsageError, "atls.api.record: results: must not be"),
    ("record-path-type", lambda c: api.record(c.p, [c.r], 5), UsageError, "atls.api.record: path: must be a path"),
    ("record-path-empty", lambda c: api.record(c.p, [c.r], ""), UsageError, "atls.api.record: path: must not be"),
    ("save-results-type", lambda c: api.save(c.p, "results"), UsageError,
     "atls.api.save: results: must be a list of RunResult"),
    ("save-out-type", lambda c: api.save(c.p, [c.r], out=None), UsageError, "atls.api.save: out: must be a path"),
    ("save-flag", lambda c: api.save(c.p, [c.r], force="yes"), UsageError, "atls.api.save: force: must be True"),
    ("compare-unknown", lambda c: api.compare(c.p, ["nosuch"]), UsageError,
     "atls.api.compare: scalers: unknown scaler 'nosuch'"),
    ("compare-unknown-in-string", lambda c: api.compare(c.p, "atls,nosuch"), UsageError,
     "atls.api.compare: scalers: unknown scaler 'nosuch'"),
    ("compare-empty", lambda c: api.compare(c.p, []), UsageError,
     "atls.api.compare: scalers: give at least one scaler name"),
    ("compare-empty-string", lambda c: api.compare(c.p, " "), UsageError,
     "atls.api.compare: scalers: give at least one scaler name"),
    ("compare-int", lambda c: api.compare(c.p, 5), UsageError, "atls.api.compare: scalers: must be a scaler's name"),
    ("compare-int-item", lambda c: api.compare(c.p, ["atls", 5]), UsageError,
     "atls.api.compare: scalers: every scaler must be a name"),
    ("compare-twice", lambda c: api.compare(c.p, ["atls", "atls"]), UsageError,
     "atls.api.compare: scalers: scaler 'atls' is given more than once"),
    ("compare-target", lambda c: api.compare(3.5, ["atls"]), UsageError, "atls.api.compare: target: must be a"),
    ("sweep-seeds-zero", lambda c: api.sweep("paper_cartesian_sweep", seeds=0), UsageError,
     "atls.api.sweep: seeds: must be >= 1, got 0"),
    ("sweep-seeds-negative", lambda c: api.sweep("paper_cartesian_sweep", seeds=-2), UsageError,
     "atls.api.sweep: seeds: must be >= 1, got -2"),
    ("sweep-seeds-type", lambda c: api.sweep("paper_cartesian_sweep", seeds="2"), UsageError,
     "atls.api.sweep: seeds: must be an integer"),
    ("sweep-seeds-bool", lambda c: api.sweep("paper_cartesian_sweep", seeds=True), UsageError,
     "atls.api.sweep: seeds: must be an integer"),
    ("sweep-workers-zero", lambda c: api.sweep("paper_cartesian_sweep", workers=0), UsageError,
     "atls.api.sweep: workers: must be >= 1, got 0"),
    ("sweep-limit-negative", lambda c: api.sweep("paper_cartesian_sweep", limit=-1), UsageError,
     "atls.api.sweep: limit: must be >= 0"),
    ("sweep-backend", lambda c: api.sweep("paper_cartesian_sweep", backend="gpu"), UsageError,
     "atls.api.sweep: backend: must be 'local' or 'ray'"),
    ("sweep-unknown-option", lambda c: api.sweep("paper_cartesian_sweep", nosuch=1), UsageError,
     "atls.api.sweep: nosuch: no such option; the options: workers,"),
    ("sweep-flag", lambda c: api.sweep("paper_cartesian_sweep", force=1), UsageError,
     "atls.api.sweep: force: must be True or False"),
    ("sweep-source", lambda c: api.sweep(None), UsageError, "atls.api.sweep: source: must be"),
    ("sweep-out", lambda c: api.sweep("paper_cartesian_sweep", out=""), UsageError, "atls.api.sweep: out: must not"),
    ("sweep-no-sweep", lambda c: api.sweep("planar_2r_spline"), ConfigError, "sweep: missing section"),
    ("bench-suite-none", lambda c: api.bench(None), UsageError, "atls.api.bench: suite: must be a built-in suite"),
    ("bench-suite-unknown", lambda c: api.bench("nosuch"), ConfigError, "no such suite file, nor a built-in suite"),
    ("bench-scalers-empty", lambda c: api.bench("quick", scalers=[]), UsageError,
     "atls.api.bench: scalers: give at least one scaler name"),
    ("bench-scalers-unknown", lambda c: api.bench("quick", scalers="nosuch"), UsageError,
     "atls.api.bench: scalers: unknown scaler 'nosuch'"),
    ("bench-workers-zero", lambda c: api.bench("quick", workers=0), UsageError,
     "atls.api.bench: workers: must be >= 1, got 0"),
    ("bench-workers-type", lambda c: api.bench("quick", workers=1.5), UsageError,
     "atls.api.bench: workers: must be an integer"),
    ("bench-backend", lambda c: api.bench("quick", backend="gpu"), UsageError,
     "atls.api.bench: backend: must be 'local' or 'ray'"),
    ("bench-overrides", lambda c: api.bench("quick", overrides=["experiment.duration"]), UsageError,
     "atls.api.bench: overrides: must be a mapping"),
    ("bench-flag", lambda c: api.bench("quick", resume="yes"), UsageError, "atls.api.bench: resume: must be True"),
    ("bench-out", lambda c: api.bench("quick", out=7), UsageError, "atls.api.bench: out: must be a path"),
]


@pytest.mark.parametrize("call,error,words", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_bad_argument_is_an_atls_error_naming_it(ctx, tmp_path, monkeypatch, call, error, words):
    monkeypatch.chdir(tmp_path)  # nothing a case might write lands in the tree
    with pytest.raises(error) as info:
        call(ctx)
    assert isinstance(info.value, AtlsError)
    assert words in str(info.value)
    assert list(Path(tmp_path).iterdir()) == []  # refused before anything was written


def test_an_unknown_name_is_an_atls_error_keeping_its_message():
    from atls import scalers

    with pytest.raises(UnknownName) as info:
        scalers.REGISTRY.resolve("nosuch")
    assert isinstance(info.value, AtlsError) and isinstance(info.value, LookupError)
    assert str(info.value).startswith("unknown scaler 'nosuch'; known: ")


@pytest.mark.filterwarnings("ignore:.*ends before the time-law does")
def test_compare_takes_one_name_or_a_comma_separated_list(ctx):
    assert [e.spec.name for e in api.compare(ctx.p, "none").entries] == ["none"]
    assert [e.spec.name for e in api.compare(ctx.p, "none, atls").entries] == ["none", "atls"]
    assert [e.spec.name for e in api.compare(ctx.p, ("atls",)).entries] == ["atls"]
