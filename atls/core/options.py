"""Declared options: a name, a type, a default and a range, written once per option.

A scaler declares its options as a tuple of :class:`Option`; :func:`effective_options`
checks what a config or a Python caller gives against them and fills in the
defaults, so that the config check, the Python API and ``summary.json`` all see
the same effective options.  A scaler that declares nothing (``None``, as a
plugin may) gets its options unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

__all__ = ["Option", "OptionError", "effective_options", "describe_options"]

_TYPES = {float: "a number", int: "an integer", bool: "true or false", str: "a string"}


class OptionError(ValueError):
    """An option that is unknown, of the wrong type or out of range; ``option`` names it."""

    def __init__(self, option: str, message: str) -> None:
        self.option, self.message = option, message
        super().__init__(f"{option}: {message}")


@dataclass(frozen=True)
class Option:
    """One option: ``kind`` is ``float``, ``int``, ``bool`` or ``str``; numbers may have a range
    ``[low, high]`` whose ends are open where ``low_open`` / ``high_open``; a string may
    have ``choices``.  Integers are accepted where a float is declared."""

    name: str
    kind: type
    default: Any
    doc: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] = ()

    def check(self, value: Any) -> Any:
        """``value`` as this option's type, or :class:`OptionError` saying what is wanted."""
        kind = self.kind
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
            raise OptionError(self.name, f"must be {_TYPES.get(kind, kind.__name__)}, got {value!r}")
        if kind is float and not math.isfinite(value):
            raise OptionError(self.name, f"must be finite, got {value!r}")
        if self.choices and value not in self.choices:
            raise OptionError(self.name, f"must be one of {', '.join(map(repr, self.choices))}, got {value!r}")
        if kind in (int, float) and not self._in_range(value):
            raise OptionError(self.name, f"must be in {self.range_text()}, got {value!r}")
        return value

    def _in_range(self, v: float) -> bool:
        if self.low is not None and (v < self.low or (self.low_open and v == self.low)):
            return False
        return not (self.high is not None and (v > self.high or (self.high_open and v == self.high)))

    def range_text(self) -> str:
        """The allowed range as text, ``[0, 1)`` (an unbounded end open, as ``(-inf``)."""
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        return f"{'(' if self.low_open or self.low is None else '['}{lo}, {hi}{')' if self.high_open or self.high is None else ']'}"

    def describe(self) -> str:
        """One line: name, type and range, default, what it does."""
        what = _TYPES.get(self.kind, self.kind.__name__)
        if self.kind in (int, float) and (self.low is not None or self.high is not None):
            what += f" in {self.range_text()}"
        if self.choices:
            what += f", one of {', '.join(self.choices)}"
        return f"{self.name} ({what}, default {self.default!r}): {self.doc}"


def effective_options(declared: Sequence[Option] | None, given: Mapping[str, Any] | None) -> dict[str, Any]:
    """The defaults of ``declared`` updated with the checked ``given`` values.

    ``declared = None`` (an undeclared plugin): ``given`` unchanged.  An unknown
    name raises :class:`OptionError` listing the known ones.
    """
    given = dict(given or {})
    if declared is None:
        return given
    by_name = {o.name: o for o in declared}
    out = {o.name: o.default for o in declared}
    for name, value in given.items():
        if name not in by_name:
            known = f"known: {', '.join(sorted(by_name))}" if by_name else "it takes none"
            raise OptionError(name, f"unknown option; {known}")
        out[name] = by_name[name].check(value)
    return out


def describe_options(declared: Sequence[Option] | None) -> list[str]:
    """One line per declared option (empty when there are none or they are not declared)."""
    return [o.describe() for o in declared or ()]
