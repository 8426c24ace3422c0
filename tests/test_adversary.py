"""The CI subset of the adversarial harness (``benchmarks/adversary.py --subset ci``, issue 19).

Every bad value of every config key through the parser (the keys read from the parsers' own
schema), and a few real ``atls`` processes per fault: a full disk (a real tmpfs), a resumed sweep
whose settings changed, misbehaving scaler plugins, two writers into one folder, a killed sweep,
a script without the main guard, API errors, values that make no sense, models that cannot be
simulated.  Each case states its expected outcome; the test fails on any case that does not meet it
(a traceback, a silent acceptance, lost or mixed rows, a hang, or another mismatch).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def adversary():
    sys.path.insert(0, str(BENCHMARKS))
    try:
        import adversary

        yield adversary
    finally:
        sys.path.remove(str(BENCHMARKS))
        sys.modules.pop("adversary", None)
        sys.modules.pop("machine", None)


def test_the_schema_covers_every_section(adversary):
    """The keys come from the parsers themselves: every section of an experiment, the sweep grid's
    parameters and the suite's keys are there, each with a kind that has bad values."""
    specs = adversary.discover_schema()
    keys = {s.key for s in specs}
    for k in ("experiment.duration", "experiment.sample_time", "robot.model", "controller.kp", "plant.timestep",
              "path.kind", "timelaw.kind", "run[0].scaler", "run[0].mass_scale", "sweep.seeds", "sweep.kv_scale",
              "suite.seeds"):
        assert k in keys, k
    assert any(k.endswith(".noise.q_pp") for k in keys)
    assert all(adversary.bad_values(s, None) for s in specs if s.kind != "param")


@pytest.mark.slow
def test_ci_subset_has_no_failures(adversary):
    results = adversary.run_all(subset="ci", jobs=2)
    assert len(results) > 300  # the key probes and the CLI cases
    failures = [r for r in results if r.outcome.verdict in adversary.FAILURES]
    lines = [f"{r.case.id}: expected {r.case.expected}; got {r.outcome.got} ({r.outcome.verdict})" for r in failures]
    assert not failures, f"{len(failures)} failed cases:\n" + "\n".join(lines)
