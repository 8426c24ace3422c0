"""What the recording and the figures share about showing signals: clipping infinite bounds."""

from __future__ import annotations

import numpy as np

__all__ = ["display_limit", "display_clip", "has_bounds"]


def display_limit(u: np.ndarray, reference: np.ndarray | None = None, factor: float = 1.5) -> float:
    """``factor`` times the larger of ``max |reference|`` and the 99th percentile of the finite
    ``|u|`` (1 when both are zero): the range a plot of ``u`` shows."""
    u = np.asarray(u, dtype=float)
    finite = u[np.isfinite(u)]
    scale = float(np.percentile(np.abs(finite), 99)) if finite.size else 0.0
    if reference is not None:
        ref = np.asarray(reference, dtype=float)
        ref = ref[np.isfinite(ref)]
        if ref.size:
            scale = max(scale, float(np.max(np.abs(ref))))
    return factor * scale if scale > 0 else 1.0


def display_clip(u: np.ndarray, reference: np.ndarray | None = None,
                 factor: float = 1.5) -> tuple[np.ndarray, float | None]:
    """Clip acceleration bounds to :func:`display_limit`; return ``(clipped, limit or None)``.

    ``U^+`` and ``U^-`` are infinite where ``Gamma'`` vanishes; a plot cannot show that.
    ``None`` when nothing needed clipping (``u`` is returned as it is).  NaN stays NaN.
    """
    u = np.asarray(u, dtype=float)
    limit = display_limit(u, reference, factor)
    with np.errstate(invalid="ignore"):
        outside = np.abs(u) > limit
    if not outside.any():
        return u, None
    return np.clip(u, -limit, limit), limit


def has_bounds(log) -> bool:
    """Whether the run's scaler logged any bound (``none`` and TOPP-RA's playback log none or some)."""
    return bool(np.isfinite(log.v_max).any() or np.isfinite(log.u_max).any() or np.isfinite(log.u_min).any())
