"""atls.interrupts: an interrupt whose KeyboardInterrupt Python swallowed still publishes nothing."""

from __future__ import annotations

import gc
import sys
import weakref

import pytest

from atls import interrupts
from atls.outputs import MARKER, staged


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
