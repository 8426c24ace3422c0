"""atls.compiled: a compiled part is used only where it imports and carries its version."""

from __future__ import annotations

import warnings

import pytest

from atls import compiled, cycle, filter as filter_module, plant


def test_a_missing_module_is_named():
    module, problem = compiled.load("_no_such_part", "VERSION", 1)
    assert module is None and problem.startswith("atls._no_such_part does not import")


def test_a_stale_build_is_refused(monkeypatch):
    import atls._cfilter as built

    monkeypatch.setattr(built, "CORE_VERSION", -1)
    module, problem = compiled.load("_cfilter", "CORE_VERSION", filter_module.CORE_VERSION)
    assert module is None and "stale build (CORE_VERSION -1" in problem


def test_pure_python_chooses_the_reference_without_a_problem(monkeypatch):
    monkeypatch.setenv(compiled.PURE_PYTHON, "1")
    assert compiled.load("_cfilter", "CORE_VERSION", filter_module.CORE_VERSION) == (None, None)


def test_a_current_build_loads():
    module, problem = compiled.load("_cfilter", "CORE_VERSION", filter_module.CORE_VERSION)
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
