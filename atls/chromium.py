"""A headless Chromium process and its DevTools pipe, with the standard library only.

:class:`Chromium` starts the browser (``find_chromium``: ``$ATLS_CHROMIUM``, else
``chromium`` and friends on ``PATH``; Debian's package is ``chromium``) with
``--remote-debugging-pipe``: the DevTools protocol's JSON messages travel on the
browser's file descriptors 3 and 4, so there is no port to pick and no WebSocket
library to install.  :class:`DevToolsPipe` sends commands and waits for their
answers, and hands every event to its listeners.

Every process the browser starts is in its own process group, which
:meth:`Chromium.close` ends (also on error or Ctrl-C when used as a context manager);
its profile lives in a temporary folder that is removed.  Pages are in
:mod:`atls.browser`.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable, Sequence

__all__ = [
    "BrowserError",
    "ChromiumNotFound",
    "Chromium",
    "DevToolsPipe",
    "find_chromium",
    "CHROMIUM_NAMES",
    "INSTALL_HINT",
]

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")
"""Executables :func:`find_chromium` looks for on ``PATH``, in this order."""

INSTALL_HINT = ("install it with `apt-get install -y chromium` (Debian/Ubuntu), "
                "or point $ATLS_CHROMIUM at a Chromium or Chrome executable")

BASE_FLAGS = (
    "--headless=new",
    "--no-sandbox",              # running as root (CI, containers)
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
    "--disable-extensions",
    "--disable-default-apps",
    "--disable-dev-shm-usage",
    "--mute-audio",
    "--hide-scrollbars",
    "--password-store=basic",
    "--use-mock-keychain",
)
"""Flags for every start: headless, and no network traffic of the browser's own
(on a closed network each of those is refused, and slows the start)."""

WEBGL_FLAGS = ("--use-angle=swiftshader", "--enable-unsafe-swiftshader")
"""Software WebGL/WebGPU, for pages that draw on a canvas (the Rerun web viewer)."""

NO_GPU_FLAGS = ("--disable-gpu",)


class BrowserError(RuntimeError):
    """The browser did not start, died, or a DevTools command failed or timed out."""


class ChromiumNotFound(BrowserError):
    """No Chromium executable was found."""


def find_chromium(explicit: str | os.PathLike | None = None) -> str | None:
    """The Chromium executable to use, or ``None``: ``explicit``, else ``$ATLS_CHROMIUM``,
    else the first of :data:`CHROMIUM_NAMES` on ``PATH``."""
    if explicit is not None:
        return shutil.which(str(explicit))
    env = os.environ.get("ATLS_CHROMIUM")
    if env:
        return shutil.which(env)
    for name in CHROMIUM_NAMES:
        p = shutil.which(name)
        if p:
            return p
    return None


class DevToolsPipe:
    """The DevTools protocol over a pipe: JSON messages ending in a NUL byte, each way.

    A reader thread parses what the browser writes: an answer (it has an ``id``) wakes
    :meth:`send`'s caller; an event goes to every listener, then wakes :meth:`wait`."""

    def __init__(self, to_browser: int, from_browser: int) -> None:
        self._w = to_browser
        self._r = from_browser
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self._cond = threading.Condition()
        self._replies: dict[int, dict] = {}
        self._listeners: list[Callable[[dict], None]] = []
        self.closed = False
        self._reader = threading.Thread(target=self._read_loop, name="chromium-devtools", daemon=True)
        self._reader.start()

    def _read_loop(self) -> None:
        buf = bytearray()
        try:
            while True:
                chunk = os.read(self._r, 1 << 20)
                if not chunk:
                    break
                buf += chunk
                while (end := buf.find(b"\0")) >= 0:
                    raw = bytes(buf[:end])
                    del buf[: end + 1]
                    try:
                        msg = json.loads(raw)
                    except ValueError:
                        continue
                    self._dispatch(msg)
        except OSError:
            pass
        finally:
            with self._cond:
                self.closed = True
                self._cond.notify_all()

    def _dispatch(self, msg: dict) -> None:
        if "id" in msg:
            with self._cond:
                self._replies[msg["id"]] = msg
                self._cond.notify_all()
            return
        for fn in list(self._listeners):
            try:
                fn(msg)
            except Exception:  # a listener's bug must not stop the reader
                pass
        with self._cond:
            self._cond.notify_all()

    def add_listener(self, fn: Callable[[dict], None]) -> None:
        """Call ``fn(event)`` for every event the browser sends (on the reader thread)."""
        self._listeners.append(fn)

    def remove_listener(self, fn: Callable[[dict], None]) -> None:
        try:
            self._listeners.remove(fn)
        except ValueError:
            pass

    def _write(self, method: str, data: bytes) -> None:
        with self._lock:
            if self.closed:
                raise BrowserError(f"{method}: the browser is gone")
            try:
                view = memoryview(data)
                while view:
                    view = view[os.write(self._w, view):]
            except OSError as e:
                raise BrowserError(f"{method}: cannot write to the browser ({e})") from e

    def send(self, method: str, params: dict | None = None, session: str | None = None,
             timeout: float = 30.0) -> dict:
        """Send one command (to a page's ``session``, or to the browser) and return its result."""
        msg_id = next(self._ids)
        msg: dict[str, Any] = {"id": msg_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        self._write(method, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout
        with self._cond:
            while msg_id not in self._replies:
                if self.closed:
                    raise BrowserError(f"{method}: the browser closed the connection")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise BrowserError(f"{method}: no answer within {timeout:g} s")
                self._cond.wait(left)
            reply = self._replies.pop(msg_id)
        if "error" in reply:
            err = reply["error"]
            raise BrowserError(f"{method}: {err.get('message', err)} {err.get('data', '')}".rstrip())
        return reply.get("result", {})

    def wait(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Wait until ``predicate()`` (checked after every event) holds; False on timeout."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0 or self.closed:
                    return predicate()
                self._cond.wait(min(left, 0.5))
        return True

    def close(self) -> None:
        for fd in (self._w, self._r):
            try:
                os.close(fd)
            except OSError:
                pass


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _spawn(exe: str, flags: Sequence[str], log_path: Path) -> tuple[subprocess.Popen, DevToolsPipe]:
    """Start ``exe`` with the DevTools pipe on its fds 3 and 4, in a process group of its own."""
    to_r, to_w = os.pipe()        # we write, the browser reads (its fd 3)
    from_r, from_w = os.pipe()    # the browser writes (its fd 4), we read
    try:
        with open(log_path, "wb") as log:
            # The pipe ends go in as the child's stdin/stdout; the shell moves them to
            # fds 3 and 4 (where --remote-debugging-pipe looks) and gives the browser
            # /dev/null and the log instead.  No preexec_fn: safe with threads.
            proc = subprocess.Popen(
                ["/bin/sh", "-c", 'exec "$@" 3<&0 4>&1 0</dev/null 1>&2', "chromium", exe, *flags],
                stdin=to_r, stdout=from_w, stderr=log, start_new_session=True, close_fds=True)
    except BaseException:
        for fd in (to_r, to_w, from_r, from_w):
            os.close(fd)
        raise
    os.close(to_r)
    os.close(from_w)
    return proc, DevToolsPipe(to_w, from_r)


class Chromium:
    """One headless Chromium process (and its children), its own temporary profile.

    ``Chromium(executable=None, width=1280, height=800, webgl=False)``: use it as a
    context manager, or call :meth:`close`.  ``webgl=True`` starts it with software
    rendering (SwiftShader) for canvas/WebGL/WebGPU pages; otherwise the GPU is off.
    ``extra_flags`` are appended to the command line.  Raises :class:`ChromiumNotFound`
    when there is no executable, :class:`BrowserError` when it does not answer within
    ``start_timeout`` seconds (with the tail of its log).
    """

    def __init__(self, executable: str | os.PathLike | None = None, *, width: int = 1280, height: int = 800,
                 webgl: bool = False, extra_flags: Sequence[str] = (), start_timeout: float = 60.0) -> None:
        exe = find_chromium(executable)
        if exe is None:
            what = (f"{executable!s} was not found" if executable else "no Chromium executable found "
                    f"(looked for $ATLS_CHROMIUM and {', '.join(CHROMIUM_NAMES)} on PATH)")
            raise ChromiumNotFound(f"{what}: {INSTALL_HINT}")
        self.executable = exe
        self.width, self.height = int(width), int(height)
        self._profile = tempfile.mkdtemp(prefix="atls-chromium-")
        self._log_path = Path(self._profile) / "chromium.log"
        self._proc: subprocess.Popen | None = None
        self._pipe: DevToolsPipe | None = None
        flags = [*BASE_FLAGS, *(WEBGL_FLAGS if webgl else NO_GPU_FLAGS),
                 f"--user-data-dir={self._profile}", f"--window-size={self.width},{self.height}",
                 "--remote-debugging-pipe", *extra_flags, "about:blank"]
        try:
            self._proc, self._pipe = _spawn(exe, flags, self._log_path)
        except BaseException:
            shutil.rmtree(self._profile, ignore_errors=True)
            raise
        try:
            self.version: dict = self._pipe.send("Browser.getVersion", timeout=start_timeout)
        except BaseException as e:
            tail = self.log_tail()
            self.close()
            if isinstance(e, BrowserError):
                raise BrowserError(f"Chromium ({exe}) did not start: {e}\n{tail}") from None
            raise

    def send(self, method: str, params: dict | None = None, session: str | None = None,
             timeout: float = 30.0) -> dict:
        """One DevTools command (see :meth:`DevToolsPipe.send`)."""
        return self.pipe.send(method, params, session, timeout)

    @property
    def pipe(self) -> DevToolsPipe:
        if self._pipe is None:
            raise BrowserError("the browser is closed")
        return self._pipe

    @property
    def pid(self) -> int | None:
        """The browser's process id, which is also its process group's (``None`` once closed)."""
        return self._proc.pid if self._proc is not None else None

    def log_tail(self, n: int = 20) -> str:
        """The last ``n`` lines the browser wrote on its standard error."""
        try:
            lines = self._log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(lines[-n:])

    def close(self) -> None:
        """End the browser and every process it started; remove its profile. Idempotent."""
        proc, self._proc = self._proc, None
        pipe, self._pipe = self._pipe, None
        if pipe is not None and proc is not None and proc.poll() is None:
            try:
                pipe.send("Browser.close", timeout=5.0)
            except BrowserError:
                pass
        if proc is not None:
            _end_group(proc)
        if pipe is not None:
            pipe.close()
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:  # last resort; close() is the way
        try:
            self.close()
        except Exception:
            pass


def _end_group(proc: subprocess.Popen) -> None:
    """Wait a little for the browser to exit, then end its process group: its helpers
    (zygote, renderers, GPU process) share it and may outlive the main process."""
    try:
        proc.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        pass
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            break
        end = time.monotonic() + 3.0
        while time.monotonic() < end and _group_alive(proc.pid):
            proc.poll()
            time.sleep(0.05)
        if not _group_alive(proc.pid):
            break
    try:
        proc.wait(timeout=3.0)
    except subprocess.TimeoutExpired:
        pass
