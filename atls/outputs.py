"""Writing a run's outputs: atomically, and never over an earlier run's unless asked.

Every file is written to a temporary name in its final folder and moved into
place with ``os.replace``, so a crash leaves either the old file or the new
one, never half of one.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator

__all__ = ["atomic_path", "write_json", "OutputExists", "prepare_dir"]


class OutputExists(FileExistsError):
    """The output folder holds an earlier run's files and ``force`` was not given."""


@contextlib.contextmanager
def atomic_path(final: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``final``; on success move it onto ``final``."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp makes the file private; outputs get the usual permissions
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)
        os.replace(tmp_path, final)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def write_json(final: Path, data: Any) -> None:
    with atomic_path(final) as tmp:
        tmp.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def prepare_dir(folder: Path, names: list[str], force: bool, create: bool = True) -> None:
    """Refuse when any of ``names`` already exists in ``folder`` (unless ``force``);
    then make the folder (unless ``create`` is False: a check only)."""
    folder = Path(folder)
    existing = [n for n in names if (folder / n).exists()]
    if existing and not force:
        raise OutputExists(
            f"{folder} already holds {', '.join(existing)} from an earlier run; "
            "pass --force to overwrite, or --out to write elsewhere"
        )
    if folder.exists() and not folder.is_dir():
        raise NotADirectoryError(20, "not a folder", str(folder))
    if create:
        folder.mkdir(parents=True, exist_ok=True)
