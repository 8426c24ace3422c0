"""atls.core.compiled: a compiled part is used only where it imports and carries its version."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import pytest

from atls.core import compiled, filter as filter_module
from atls.sim import cycle, plant


def test_a_missing_module_is_named():
    module, problem = compiled.load("_no_such_part", "VERSION", 1)
    assert module is None and problem.startswith("atls._no_such_part does not import")


def test_a_stale_build_is_refused(monkeypatch):
    import atls.core._cfilter as built

    monkeypatch.setattr(built, "CORE_VERSION", -1)
    module, problem = compiled.load("core._cfilter", "CORE_VERSION", filter_module.CORE_VERSION)
    assert module is None and "stale build (CORE_VERSION -1" in problem


def test_pure_python_chooses_the_reference_without_a_problem(monkeypatch):
    monkeypatch.setenv(compiled.PURE_PYTHON, "1")
    assert compiled.load("core._cfilter", "CORE_VERSION", filter_module.CORE_VERSION) == (None, None)


def test_a_current_build_loads():
    module, problem = compiled.load("core._cfilter", "CORE_VERSION", filter_module.CORE_VERSION)
    assert problem is None and module.CORE_VERSION == filter_module.CORE_VERSION


@pytest.mark.parametrize("category", [filter_module.CoreFallbackWarning, plant.PlantFallbackWarning,
                                      cycle.CycleFallbackWarning])
def test_each_part_warns_in_its_own_category(category):
    assert issubclass(category, compiled.FallbackWarning)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        compiled.warn_fallback("atls._x does not import (gone)", "the reference runs", category)
    (w,) = caught
    assert w.category is category
    assert str(w.message).startswith("atls._x does not import (gone); the reference runs (same results, slower)")
    assert "ATLS_PURE_PYTHON=1" in str(w.message)


def test_settle_checks_once_and_warns_once():
    """The first call runs the check and stores its outcome as module attributes; later calls reuse it."""
    calls, namespace = [], {}

    def check():
        calls.append(1)
        return None, "Python", "atls._x does not import (gone)"

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        first = compiled.settle(namespace, ("_x", "IMPLEMENTATION", "PROBLEM"), check, "the reference runs",
                                plant.PlantFallbackWarning)
        again = compiled.settle(namespace, ("_x", "IMPLEMENTATION", "PROBLEM"), check, "the reference runs",
                                plant.PlantFallbackWarning)
    assert first == again == (None, "Python", "atls._x does not import (gone)") and len(calls) == 1
    assert namespace == {"_x": None, "IMPLEMENTATION": "Python", "PROBLEM": "atls._x does not import (gone)"}
    assert [w.category for w in caught] == [plant.PlantFallbackWarning]


_FIRST_USE = """
import sys, warnings
warnings.simplefilter("always")
sys.modules["atls.sim._cplant"] = None  # 'import atls.sim._cplant' raises ImportError
with warnings.catch_warnings(record=True) as caught:
    import atls.core.filter as f, atls.sim.plant as p, atls.sim.cycle as c
    before = [name for m in (f, p, c) for name in ("IMPLEMENTATION", "_Core", "_cplant", "_ccycle") if name in vars(m)]
    n_import = len(caught)
    got = (f.IMPLEMENTATION, p.IMPLEMENTATION, p.IMPLEMENTATION, c.IMPLEMENTATION, p.C_LOOP_PROBLEM is not None)
print(before, n_import, got, [w.category.__name__ for w in caught])
"""


def test_the_checks_run_on_first_use_not_at_import():
    """Importing runs no check; the first read of ``IMPLEMENTATION`` does, and a fallback warns once."""
    env = {k: v for k, v in os.environ.items() if k != compiled.PURE_PYTHON}
    out = subprocess.run([sys.executable, "-c", _FIRST_USE], env=env, capture_output=True, text=True, check=True)
    want = (f"[] 0 ('{filter_module.IMPLEMENTATION}', 'Python', 'Python', '{cycle.IMPLEMENTATION}', True) "
            "['PlantFallbackWarning']")
    assert out.stdout.strip() == want, out.stderr
