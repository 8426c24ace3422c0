"""Every public name of atls.api and of atls.core has a docstring that speaks of its arguments.

A public name: one of the module's ``__all__`` (of :mod:`atls.api`: re-exports included, what a user
of the API reaches), else a module attribute without a leading underscore defined in the module;
for a class, also its public methods and properties.  A function with parameters passes when
each parameter's name appears in its docstring or the docstring has an ``Args:`` / ``Parameters``
section.  A dataclass's generated ``Name(field: type, ...)`` text is no docstring.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re

import atls.core

MODULES = ["atls.api", *sorted(f"atls.core.{m.name}" for m in pkgutil.iter_modules(atls.core.__path__))]
SECTION = re.compile(r"^\s*(Args|Arguments|Parameters)\s*:?\s*$", re.M)


def _public(module) -> list[tuple[str, object]]:
    names = getattr(module, "__all__", None)
    own = names is None or module.__name__ != "atls.api"
    if names is None:
        names = [n for n in vars(module) if not n.startswith("_")]
    out = []
    for name in names:
        value = getattr(module, name)
        if not (inspect.isclass(value) or inspect.isfunction(value)):
            continue  # constants are documented by the text after them, which Python does not keep
        if own and getattr(value, "__module__", None) != module.__name__:
            continue  # a re-export: checked in its own module
        out.append((name, value))
    return out


def _doc(obj) -> str:
    doc = inspect.getdoc(obj) or ""
    if inspect.isclass(obj) and doc.startswith(f"{obj.__name__}("):
        return ""  # the dataclass decorator's signature, not a docstring
    return doc


def _problem(obj) -> str | None:
    """Why the docstring of ``obj`` falls short, or None."""
    doc = _doc(obj)
    if not doc.strip():
        return "no docstring"
    if not callable(obj) or inspect.isclass(obj):
        return None
    try:
        params = [p for p in inspect.signature(obj).parameters if p not in ("self", "cls")]
    except (TypeError, ValueError):
        return None
    if not params or SECTION.search(doc):
        return None
    missing = [p for p in params if p not in doc]
    return f"says nothing of {', '.join(missing)}" if missing else None


def _members(cls) -> list[tuple[str, object]]:
    out = []
    for name, raw in vars(cls).items():
        if name.startswith("_"):
            continue
        if isinstance(raw, property):
            out.append((name, raw))
        elif inspect.isfunction(raw) or isinstance(raw, (classmethod, staticmethod)):
            out.append((name, getattr(cls, name)))
    return out


def undocumented() -> list[str]:
    found = []
    for module_name in MODULES:
        module = importlib.import_module(module_name)
        for name, value in _public(module):
            problem = _problem(value)
            if problem:
                found.append(f"{module_name}.{name}: {problem}")
            if inspect.isclass(value):
                for member, obj in _members(value):
                    problem = _problem(obj) if not isinstance(obj, property) else (
                        None if (obj.__doc__ or "").strip() else "no docstring")
                    if problem:
                        found.append(f"{module_name}.{name}.{member}: {problem}")
    return found


def test_the_walk_finds_the_api_and_the_core():
    names = {f"{m}.{n}" for m in MODULES for n, _ in _public(importlib.import_module(m))}
    assert {"atls.api.experiment", "atls.api.run", "atls.api.RunResult", "atls.core.paths.GeometricPath",
            "atls.core.filter.ATLSFilter", "atls.core.timelaws.Trapezoidal"} <= names
    assert len(names) > 80


def test_the_check_tells_a_bare_function():
    def bare(speed: float) -> float:
        return speed

    def vague(speed: float) -> float:
        """Something."""
        return speed

    assert _problem(bare) == "no docstring"
    assert _problem(vague) == "says nothing of speed"
    assert _problem(_problem) is None


def test_every_public_name_is_documented():
    missing = undocumented()
    assert not missing, f"{len(missing)} public names short of a docstring:\n" + "\n".join(missing)
