"""Plain-text tables of run figures, as the CLI prints them."""

from __future__ import annotations

import math
from typing import Sequence

__all__ = ["fmt", "render"]


def fmt(v, spec: str) -> str:
    """One cell: ``-`` for a missing figure, ``inf``/``nan`` as such, else ``format(v, spec)``."""
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return format(v, spec)


def render(title: str, head: Sequence[str], lines: Sequence[Sequence[str]], left: int = 1) -> str:
    """A titled table: the first ``left`` columns left-aligned, the others right-aligned."""
    widths = [max(len(h), *(len(line[i]) for line in lines)) if lines else len(h) for i, h in enumerate(head)]

    def row(cells) -> str:
        return "  ".join(c.ljust(w) if i < left else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))

    return "\n".join([f"== {title} ==", row(head), row(["-" * w for w in widths]), *(row(line) for line in lines)])
