"""atls.experiment.interrupts: an interrupt whose KeyboardInterrupt Python swallowed still publishes nothing."""

from __future__ import annotations

import gc
import sys
import weakref

import pytest

from atls.experiment import interrupts
from atls.outputs.atomic import MARKER, staged


class _Node:
    pass


def _swallowed_interrupt() -> list:
    """The handler runs inside a weakref callback, as it can while matplotlib draws: Python hands
    the KeyboardInterrupt to sys.unraisablehook ('Exception ignored') and goes on."""
    seen: list = []
    hook, sys.unraisablehook = sys.unraisablehook, lambda u: seen.append(u.exc_type)
    try:
        node = _Node()
        ref = weakref.ref(node, lambda _: interrupts.handle(2, None))  # noqa: F841 - the callback needs it alive
        del node
        gc.collect()
    finally:
        sys.unraisablehook = hook
    return seen


def test_a_swallowed_interrupt_is_still_requested():
    interrupts.clear()
    assert _swallowed_interrupt() == [KeyboardInterrupt]  # no exception reaches us
    assert interrupts.requested()
    with pytest.raises(KeyboardInterrupt):
        interrupts.check()
    interrupts.clear()
    interrupts.check()


def test_staged_outputs_are_not_published_after_a_swallowed_interrupt(tmp_path):
    folder = tmp_path / "exp"
    interrupts.clear()
    try:
        with pytest.raises(KeyboardInterrupt):
            with staged(folder, [MARKER, "a.txt"], force=False) as stage:
                (stage / "a.txt").write_text("x")
                (stage / MARKER).write_text("{}")
                assert _swallowed_interrupt() == [KeyboardInterrupt]
    finally:
        interrupts.clear()
    assert not folder.exists()  # nothing published, the staging folder and the made folder gone


class _SwallowingBackend:
    """Yields two finished rows, with an interrupt swallowed between them."""

    def rows(self, jobs, points):
        yield {"run_id": points[0]["run_id"], "status": "ok", "e_max": 1.0}
        assert _swallowed_interrupt() == [KeyboardInterrupt]
        yield {"run_id": points[1]["run_id"], "status": "ok", "e_max": 2.0}


def test_a_sweep_that_swallowed_an_interrupt_returns_interrupted_with_its_table(tmp_path):
    from atls.sweep.runner import run_points
    from atls.sweep.table import read_table

    points = [{"run_id": "a"}, {"run_id": "b"}, {"run_id": "c"}]
    table, by_id = tmp_path / "runs.parquet", {}
    interrupts.clear()
    try:
        done = run_points(_SwallowingBackend(), None, points, table, by_id, points, {}, progress=False)
    finally:
        interrupts.clear()
    assert done.interrupted and done.new == 2  # so run_sweep / run_bench publish no statistics or report
    assert [r["run_id"] for r in read_table(table)] == ["a", "b"]  # what was done is kept
