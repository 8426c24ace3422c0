"""Ctrl-C and SIGTERM for the command: the request is recorded where Python could lose it.

Python raises :class:`KeyboardInterrupt` wherever the main thread is when the signal
arrives.  Raised inside a weakref callback or a ``__del__`` (matplotlib runs such
callbacks while it draws), the exception is only printed ("Exception ignored in ...")
and the work goes on, so a run interrupted there would finish and publish its outputs.
The command's handler (:func:`handle`) therefore also records the request, and whatever
publishes outputs calls :func:`check` first: an interrupted command never publishes.
"""

from __future__ import annotations

__all__ = ["handle", "check", "requested", "clear"]

_requested = False


def handle(signum, frame) -> None:
    """The signal handler: record the request, then stop the work where it is."""
    global _requested
    _requested = True
    raise KeyboardInterrupt


def requested() -> bool:
    """Whether an interrupt arrived since the last :func:`clear`."""
    return _requested


def check() -> None:
    """Raise :class:`KeyboardInterrupt` if an interrupt arrived, even one whose exception was lost."""
    if _requested:
        raise KeyboardInterrupt


def clear() -> None:
    global _requested
    _requested = False
