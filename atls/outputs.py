"""Writing outputs: atomically, all together or not at all, and never over an earlier run's unless asked.

Every file is written to a temporary name and moved into place with
``os.replace``, so a crash leaves either the old file or the new one, never half
of one.  An experiment's outputs (``summary.json``, the recording, the figures)
are written into a hidden staging folder beside them and published together at
the end, ``summary.json`` last (:func:`staged`): a folder holds a *finished*
run exactly when it holds ``summary.json``.  An interrupted or killed run
leaves no summary; the next run removes what it left (its staging folder,
hidden temporary files, outputs without a summary) instead of calling them an
earlier run's.  A write that fails (disk full, no permission) raises
:class:`~atls.errors.WriteError` naming the file.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator, Sequence

from atls import interrupts
from atls.errors import OutputExists, UsageError, WriteError

__all__ = ["atomic_path", "write_json", "OutputExists", "prepare_dir", "out_root", "staged", "clean_debris", "MARKER", "run_output_names",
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


MARKER = "summary.json"
"""The file whose presence makes a folder hold a finished run (it is published last)."""
_STAGING = ".atls-staging-"


def prepare_dir(folder: Path, names: Sequence[str], force: bool, create: bool = True) -> None:
    """Refuse when ``folder`` holds a finished earlier run (its :data:`MARKER`) unless ``force``;
    then make the folder (unless ``create`` is False: a check only)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise WriteError(folder, "not a folder")
    if (folder / MARKER).exists() and not force:
        existing = [n for n in names if (folder / n).exists()]
        raise OutputExists(
            f"{folder} already holds {', '.join(existing)} from an earlier run; "
            "pass --force to overwrite, or --out to write elsewhere"
        )
    if create:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise WriteError(folder, exc.strerror or str(exc)) from None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_debris(folder: Path, names: Sequence[str]) -> list[Path]:
    """Remove what an interrupted or killed run left in ``folder``: staging folders of processes
    that are gone, hidden temporary files of ``names``, and ``names`` themselves when no
    :data:`MARKER` says they are a finished run.  Returns what was removed."""
    import shutil

    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed = []
    for p in folder.iterdir():
        stale_stage = p.name.startswith(_STAGING) and p.is_dir() and not _pid_alive(
            int(p.name[len(_STAGING):].split("-")[0] or 0))
        stale_tmp = p.is_file() and p.name.endswith(".tmp") and any(p.name.startswith(f".{n}.") for n in names)
        orphan = p.name in names and not (folder / MARKER).exists()
        if stale_stage:
            shutil.rmtree(p, ignore_errors=True)
        elif stale_tmp or orphan:
            with contextlib.suppress(OSError):
                p.unlink()
        else:
            continue
        removed.append(p)
    return removed


@contextlib.contextmanager
def staged(folder: Path, names: Sequence[str], force: bool) -> Iterator[Path]:
    """A staging folder for one experiment's outputs ``names``; published into ``folder`` together.

    Yields the staging folder to write into.  On success the previous run's files are
    removed (its :data:`MARKER` first), the new ones moved in, the marker last; on any
    exception (Ctrl-C included) the staging folder is removed and ``folder`` is left as it
    was (made empty folders removed too).
    """
    import shutil

    folder = Path(folder)
    created = not folder.exists()
    prepare_dir(folder, names, force)
    clean_debris(folder, names)
    try:
        stage = Path(tempfile.mkdtemp(prefix=f"{_STAGING}{os.getpid()}-", dir=folder))
    except OSError as exc:
        raise WriteError(folder, exc.strerror or str(exc)) from None
    try:
        try:
            yield stage
        except WriteError as exc:  # name the file where it was to go, not its staging place
            raise WriteError(str(exc.file).replace(str(stage), str(folder)), exc.reason) from None
        interrupts.check()  # an interrupt whose exception Python swallowed publishes nothing either
        _publish(stage, folder, names)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        if created:
            with contextlib.suppress(OSError):
                folder.rmdir()  # only when empty
        raise
    shutil.rmtree(stage, ignore_errors=True)


def _publish(stage: Path, folder: Path, names: Sequence[str]) -> None:
    new = [n for n in names if (stage / n).exists()]
    try:
        with contextlib.suppress(FileNotFoundError):
            (folder / MARKER).unlink()  # from here until the end the folder holds no finished run
        for n in names:
            if n not in new:
                with contextlib.suppress(FileNotFoundError):
                    (folder / n).unlink()  # an earlier run's file this run does not write
        for n in sorted(new, key=lambda n: n == MARKER):
            os.replace(stage / n, folder / n)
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
