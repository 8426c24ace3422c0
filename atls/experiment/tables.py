"""Plain-text tables of run figures, as the commands print them (one renderer for all)."""

from __future__ import annotations

import math
from typing import Sequence

__all__ = ["fmt", "render"]


def fmt(v, spec: str = ".3g") -> str:
    """One cell: ``-`` for a missing figure, ``inf``/``nan`` as such, else ``format(v, spec)``
    (a negative zero prints as zero)."""
    if v is None:
        return "-"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        if v == 0.0:
            v = 0.0
    return format(v, spec)


def render(title: str | None, head: Sequence[str], lines: Sequence[Sequence[str]], left: int = 1,
           groups: Sequence[tuple[str, int]] | None = None) -> str:
    """A table: the first ``left`` columns left-aligned, the others right-aligned.

    ``title`` (when given) goes above as ``== title ==``; ``groups`` are ``(title, columns)``
    spans drawn centred over their columns in a line above the head (an empty title leaves
    its columns' span blank).
    """
    widths = [max(len(h), *(len(line[i]) for line in lines)) if lines else len(h) for i, h in enumerate(head)]

    def row(cells) -> str:
        return "  ".join(c.ljust(w) if i < left else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))

    out = [f"== {title} =="] if title is not None else []
    if groups:
        spans, i = [], 0
        for name, count in groups:
            span = sum(widths[i:i + count]) + 2 * (count - 1)
            spans.append(name.center(span) if name else " " * span)
            i += count
        out.append("  ".join(spans).rstrip())
    out += [row(head), row(["-" * w for w in widths]), *(row(line) for line in lines)]
    return "\n".join(out)
