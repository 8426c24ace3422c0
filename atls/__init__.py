"""atls: online trajectory scaling of robot manipulators (Gerelli & Guarino Lo Bianco, IEEE TIE 2009)."""

from atls.filter import ATLSFilter, Bounds, Sample

__all__ = ["ATLSFilter", "Bounds", "Sample"]
__version__ = "0.1.0"
