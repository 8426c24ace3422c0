"""What a command writes: atomically and all together (:mod:`atls.outputs.atomic`), the files of a
run or a comparison (:mod:`atls.outputs.write`), the figures and the Rerun recording.

Imports only the layers below it; :mod:`atls.outputs.atomic` is its bottom, which the other
modules here write through.
"""

from __future__ import annotations

import importlib
import warnings
from typing import Any

# atls.outputs was one module until 0.3; its names stay reachable here for one release.
_OLD_NAMES = {
    **dict.fromkeys(["atomic_path", "write_json", "OutputExists", "claimed", "lock_path", "prepare_dir", "out_root",
                     "staged", "clean_debris", "MARKER"], "atomic"),
    **dict.fromkeys(["run_output_names", "compare_output_names", "write_run_outputs", "write_compare_outputs"],
                    "write"),
}


def __getattr__(name: str) -> Any:
    if name not in _OLD_NAMES:
        raise AttributeError(f"module 'atls.outputs' has no attribute {name!r}")
    home = f"atls.outputs.{_OLD_NAMES[name]}"
    warnings.warn(f"atls.outputs.{name} is deprecated: import it from {home}", DeprecationWarning, stacklevel=2)
    value = globals()[name] = getattr(importlib.import_module(home), name)  # warned once
    return value
