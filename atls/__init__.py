"""atls: online trajectory scaling of robot manipulators (Gerelli & Guarino Lo Bianco, IEEE TIE 2009).

The filter: :class:`ATLSFilter`, :class:`Bounds`, :class:`Sample`.  Whole experiments from
Python: :mod:`atls.api` (``from atls import api``; ``api.load``, ``api.prepare``, ``api.run``,
``api.compare``, ``api.sweep``, ...).  A scaler of one's own: :mod:`atls.scalers`
(``register``, ``Option``, ``PathSample``).  Only the filter is imported here, so that
``import atls`` stays light.
"""

import importlib.metadata

from atls.filter import ATLSFilter, Bounds, Sample

try:
    __version__ = importlib.metadata.version("atls")
except importlib.metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "unknown"

__all__ = ["ATLSFilter", "Bounds", "Sample", "__version__"]
