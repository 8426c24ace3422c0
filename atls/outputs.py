"""Writing outputs: atomically, and never over an earlier run's unless asked.

Every file is written to a temporary name in its final folder and moved into
place with ``os.replace``, so a crash leaves either the old file or the new
one, never half of one.  A write that fails (disk full, no permission) raises
:class:`~atls.errors.WriteError` naming the file.  :func:`write_run_outputs`
and :func:`write_compare_outputs` write what ``atls run`` and ``atls compare``
leave in an experiment's folder.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator, Sequence

from atls.errors import OutputExists, UsageError, WriteError

__all__ = ["atomic_path", "write_json", "OutputExists", "prepare_dir", "out_root", "run_output_names",
           "compare_output_names", "write_run_outputs", "write_compare_outputs"]


@contextlib.contextmanager
def atomic_path(final: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``final``; on success move it onto ``final``."""
    final = Path(final)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
    except OSError as exc:
        raise WriteError(final, exc.strerror or str(exc)) from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp makes the file private; outputs get the usual permissions
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)
        os.replace(tmp_path, final)
    except OSError as exc:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        if isinstance(exc, WriteError):
            raise
        raise WriteError(final, exc.strerror or str(exc)) from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def write_json(final: Path, data: Any) -> None:
    with atomic_path(final) as tmp:
        tmp.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")


def prepare_dir(folder: Path, names: Sequence[str], force: bool, create: bool = True) -> None:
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
        raise WriteError(folder, "not a folder")
    if create:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise WriteError(folder, exc.strerror or str(exc)) from None


def out_root(command: str, value: str | Path) -> Path:
    """The ``--out`` folder of ``command``: refused (a usage error) when it is an existing file."""
    p = Path(value)
    for q in (p, *p.parents):
        if q.exists():
            if not q.is_dir():
                raise UsageError(command, "--out", f"{q} is a file, not a folder")
            break
    return p


def run_output_names(experiment) -> list[str]:
    from atls.figures import FIGURE_FILES

    return ["summary.json", f"{experiment.name}.rrd", *FIGURE_FILES.values()]


def compare_output_names(experiment) -> list[str]:
    return ["summary.json", f"{experiment.name}_compare.rrd", "compare_overlay.png"]


def write_run_outputs(out_dir: Path, prepared, results: Sequence, summary: dict, *, figures: bool = True,
                      recording: bool = True) -> list[Path]:
    """``atls run``'s files: the recording, the paper figures, then summary.json (last: when it is
    there, the files beside it are this run's).  Returns the files written, summary first."""
    from atls.summary import json_safe

    written: list[Path] = []
    if recording:
        from atls.recording import record_experiment

        rrd = Path(out_dir) / f"{prepared.experiment.name}.rrd"
        record_experiment(rrd, prepared.experiment.name, results, prepared)
        written.append(rrd)
    if figures:
        from atls.figures import paper_figures

        written += paper_figures(out_dir, results, prepared)
    write_json(Path(out_dir) / "summary.json", json_safe(summary))
    return [Path(out_dir) / "summary.json", *written]


def write_compare_outputs(out_dir: Path, comparison, summary: dict, *, figures: bool = True,
                          recording: bool = True) -> list[Path]:
    """``atls compare``'s files: summary.json, one recording of every scaler's run, the overlay."""
    from atls.summary import json_safe

    prepared, results = comparison.prepared, comparison.results
    write_json(Path(out_dir) / "summary.json", json_safe(summary))
    written = [Path(out_dir) / "summary.json"]
    if recording and results:
        from atls.recording import record_experiment

        rrd = Path(out_dir) / f"{prepared.experiment.name}_compare.rrd"
        record_experiment(rrd, f"{prepared.experiment.name}_compare", results, prepared)
        written.append(rrd)
    if figures and results:
        from atls.overlay import overlay_figure

        written.append(overlay_figure(Path(out_dir) / "compare_overlay.png", results, prepared))
    return written
