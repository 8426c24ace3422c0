"""The package's compiled parts, each used only once it is checked: the filter core
(``atls._cfilter``), the plant's substep loop (``atls._cplant``) and the control cycle's kernel
(``atls._ccycle``).

Each has a pure-Python reference with the same bits.  A compiled part is used where it imports,
carries its interface version and passes its module's own check of bits; otherwise a
:class:`FallbackWarning` (one subclass per part) says why, and the reference runs.
``ATLS_PURE_PYTHON=1`` chooses every reference without a warning.
"""

from __future__ import annotations

import importlib
import os
import warnings
from types import ModuleType

__all__ = ["PURE_PYTHON", "FallbackWarning", "load", "warn_fallback"]

PURE_PYTHON = "ATLS_PURE_PYTHON"
"""The environment variable that chooses the pure-Python references."""


class FallbackWarning(RuntimeWarning):
    """A compiled part was expected but is not used; its (identical, slower) Python reference runs."""


def load(name: str, version_name: str, version: int) -> tuple[ModuleType | None, str | None]:
    """``atls.<name>`` when it imports and its ``version_name`` is ``version``: ``(module, None)``;
    ``(None, None)`` under ``ATLS_PURE_PYTHON``; else ``(None, why not)``."""
    if os.environ.get(PURE_PYTHON):
        return None, None
    try:
        module = importlib.import_module(f"atls.{name}")
    except ImportError as e:
        return None, f"atls.{name} does not import ({e})"
    built = getattr(module, version_name, None)
    if built != version:
        return None, f"atls.{name} is a stale build ({version_name} {built}, expected {version})"
    return module, None


def warn_fallback(problem: str, instead: str, category: type[FallbackWarning]) -> None:
    """Warn, at the import of the module that falls back, that ``instead`` runs because of ``problem``."""
    warnings.warn(f"{problem}; {instead} (same results, slower). Rebuild with `pip install -e .`, or set "
                  f"{PURE_PYTHON}=1 to choose it.", category, stacklevel=3)
