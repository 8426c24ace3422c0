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
:class:`~atls.core.errors.WriteError` naming the file.

One process writes into a folder at a time (:func:`claimed`): a command takes the folder's
lock, a kernel ``flock`` on a hidden file beside the folder, before any work and holds it until
its outputs are published; another atls process is refused meanwhile, ``--force`` or not.  The
kernel lets go of the lock when its process ends, killed included, so a lock file left behind
never blocks the next command.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import tempfile
import threading
from pathlib import Path
from typing import Any, Iterator, Sequence

from atls.core.errors import OutputExists, UsageError, WriteError
from atls.experiment import interrupts

__all__ = ["atomic_path", "write_json", "OutputExists", "claimed", "lock_path", "prepare_dir", "out_root", "staged",
           "clean_debris", "MARKER"]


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


# --- one writer per folder ----------------------------------------------------------------

LOCK_SUFFIX = ".atls-lock"
"""A folder's lock file is ``.<folder name>`` + this, beside the folder (never among its files)."""

_held: dict[Path, list[int]] = {}  # folder -> [thread holding it, depth]: claims nest within a thread
_held_guard = threading.Lock()


def lock_path(folder: Path) -> Path:
    """The lock file of ``folder``: hidden, beside it, so that it is neither an output nor debris."""
    folder = Path(folder).resolve()
    return folder.parent / f".{folder.name}{LOCK_SUFFIX}"


def _made_parents(folder: Path) -> list[Path]:
    """Make ``folder`` and its missing parents; return those it made, deepest first."""
    missing = [q for q in (folder, *folder.parents) if not q.exists()]
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WriteError(folder, exc.strerror or str(exc)) from None
    return missing


def _is_open_file(fd: int, path: Path) -> bool:
    """Whether ``path`` still names the file open as ``fd`` (a releasing holder removes it)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return False
    own = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (own.st_dev, own.st_ino)


def _holder(fd: int) -> str:
    """`` (pid N)`` of the process holding the lock, as it wrote it; empty when unknown."""
    with contextlib.suppress(OSError, ValueError):
        return f" (pid {int(os.pread(fd, 32, 0).decode().strip())})"
    return ""


def _open_lock(lock: Path) -> int | None:
    """The lock file, opened (made when missing); ``None`` when its folder has just gone."""
    try:
        return os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
    except FileNotFoundError:  # a parent removed by a holder that just let go
        return None
    except OSError as exc:
        raise WriteError(lock, exc.strerror or str(exc)) from None


def _flock(fd: int, lock: Path, shown: Path) -> None:
    """Lock ``fd`` without waiting; when another process holds it, close ``fd`` and refuse."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = _holder(fd)
        os.close(fd)
        raise OutputExists(f"another atls process{holder} is writing to {shown} right now; wait for it to finish, "
                           "or pass --out to write elsewhere (--force does not override a running process)") from None
    except OSError as exc:
        os.close(fd)
        raise WriteError(lock, exc.strerror or str(exc)) from None


def _lock(folder: Path, shown: Path) -> tuple[int, list[Path]]:
    """Take ``folder``'s lock without waiting: its open file and the folders made for it (``shown``:
    the folder as the refusal names it).

    ``flock`` locks belong to the open file, so the kernel lets go when the holder ends, however
    it ends: a lock file a killed process left is taken by the next.  A holder removes the file as
    it lets go; one opened just before is then no longer the lock, and is opened again."""
    lock = lock_path(folder)
    made: list[Path] = []
    try:
        for _ in range(100):
            made += [p for p in _made_parents(lock.parent) if p not in made]
            fd = _open_lock(lock)
            if fd is None:
                continue
            _flock(fd, lock, shown)
            if _is_open_file(fd, lock):
                with contextlib.suppress(OSError):  # the pid is for a refused process's message only
                    os.ftruncate(fd, 0)
                    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
                return fd, made
            os.close(fd)
        raise WriteError(lock, "could not be locked (removed again and again)")
    except BaseException:
        _remove_empty(made)
        raise


def _remove_empty(folders: Sequence[Path]) -> None:
    for p in folders:  # deepest first
        with contextlib.suppress(OSError):
            p.rmdir()  # only when empty


def _unlock(folder: Path, fd: int, made: Sequence[Path]) -> None:
    """Remove the lock file while still holding it (a process waiting on it then sees it is gone),
    let go, and remove the folders made for it when they are left empty."""
    with contextlib.suppress(OSError):
        if _is_open_file(fd, lock_path(folder)):
            lock_path(folder).unlink()
    os.close(fd)
    _remove_empty(made)


@contextlib.contextmanager
def claimed(folder: Path) -> Iterator[Path]:
    """Hold ``folder`` as this process's, for writing: no other atls process may write there
    meanwhile (:class:`OutputExists`, at once, whatever ``--force`` says).  Claims of one folder nest
    within a thread (the command claims, then :func:`staged` claims again); another thread of this
    process is refused like another process.  Yields the folder."""
    key = Path(folder).resolve()
    me = threading.get_ident()
    with _held_guard:
        entry = _held.get(key)
        if entry is not None and entry[0] != me:
            raise OutputExists(f"another thread of this process is writing to {Path(folder)} right now; "
                               "pass a different out folder")
        if entry is not None:
            entry[1] += 1
    if entry is not None:
        try:
            yield Path(folder)
        finally:
            with _held_guard:
                entry[1] -= 1
        return
    fd, made = _lock(key, Path(folder))
    with _held_guard:
        _held[key] = [me, 1]
    try:
        yield Path(folder)
    finally:
        with _held_guard:
            del _held[key]
        _unlock(key, fd, made)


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

    Yields the staging folder to write into.  ``folder`` is :func:`claimed` throughout (another atls
    process writing there is refused first).  On success the previous run's files are
    removed (its :data:`MARKER` first), the new ones moved in, the marker last; on any
    exception (Ctrl-C included) the staging folder is removed and ``folder`` is left as it
    was (made empty folders removed too).
    """
    with claimed(folder), _staging(folder, names, force) as stage:
        yield stage


@contextlib.contextmanager
def _staging(folder: Path, names: Sequence[str], force: bool) -> Iterator[Path]:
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
