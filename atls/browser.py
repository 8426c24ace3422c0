"""A page in headless Chromium as a reader sees it: its screenshot and what it said on its console.

For tests and scripts: open a local HTML file (or a URL), wait for it to load, take a
PNG screenshot and collect the page's console messages and requests::

    from atls.browser import render_html
    shot = render_html("report.html", width=1280, height=900)
    assert not shot.errors, shot.errors          # console errors and uncaught exceptions
    assert not shot.external_requests            # a self-contained page reaches nothing
    Path("report.png").write_bytes(shot.png)

Standard library only.  The browser process and the DevTools pipe are in
:mod:`atls.chromium`; :class:`Browser` adds pages to it.  What a page collects
(:attr:`Page.messages`):

* ``Runtime.consoleAPICalled``: ``console.log/info/warn/error/...`` calls;
* ``Runtime.exceptionThrown``: uncaught exceptions and unhandled rejections;
* ``Log.entryAdded``: what the browser itself reports (failed loads, violations...).

:attr:`PageShot.errors` keeps those at level ``error`` (console errors, asserts,
uncaught exceptions, browser errors), one line each; :attr:`PageShot.requests`
lists every URL the page asked for, and :attr:`PageShot.external_requests` those
outside ``file:``, ``data:``, ``blob:`` and ``about:``.
"""

from __future__ import annotations

import base64
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from atls.chromium import INSTALL_HINT, BrowserError, Chromium, ChromiumNotFound, find_chromium

__all__ = [
    "Browser",
    "BrowserError",
    "ChromiumNotFound",
    "ConsoleMessage",
    "Page",
    "PageShot",
    "find_chromium",
    "render_html",
    "INSTALL_HINT",
]

_LOCAL_SCHEMES = ("file", "data", "blob", "about")


@dataclass(frozen=True)
class ConsoleMessage:
    """One thing the page or the browser reported."""

    source: str   # "console", "exception" or "log" (the DevTools event it came from)
    level: str    # "error", "warning", "info", "debug", "log", ...
    text: str
    url: str = ""
    line: int | None = None   # 0-based, as the protocol gives it

    def __str__(self) -> str:
        if self.url and self.line is not None:
            where = f" ({self.url}:{self.line + 1})"
        else:
            where = f" ({self.url})" if self.url else ""
        return f"[{self.source} {self.level}] {self.text}{where}"

    @property
    def is_error(self) -> bool:
        return self.level in ("error", "assert") or self.source == "exception"


@dataclass
class PageShot:
    """What :func:`render_html` returns: the PNG, every message, every URL asked for."""

    png: bytes
    messages: list[ConsoleMessage] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)

    @property
    def errors(self) -> list[str]:
        """Console errors, asserts, uncaught exceptions and browser errors, one line each."""
        return [str(m) for m in self.messages if m.is_error]

    @property
    def external_requests(self) -> list[str]:
        """URLs asked for outside ``file:``, ``data:``, ``blob:`` and ``about:``."""
        return [u for u in self.requests if u.split(":", 1)[0] not in _LOCAL_SCHEMES]


class Browser(Chromium):
    """A :class:`atls.chromium.Chromium` that opens pages: ``Browser(width=1280, height=800,
    webgl=False)``, a context manager; :meth:`new_page` opens a tab."""

    def new_page(self, width: int | None = None, height: int | None = None) -> "Page":
        """A new tab of ``width`` x ``height`` CSS pixels (default: the browser's size)."""
        return Page(self, width or self.width, height or self.height)


def _remote_object_text(obj: dict) -> str:
    if "value" in obj:
        v = obj["value"]
        return v if isinstance(v, str) else json.dumps(v)
    return str(obj.get("description") or obj.get("unserializableValue") or obj.get("type", ""))


def _message(method: str, p: dict) -> ConsoleMessage | None:
    """The message a DevTools event carries, or ``None`` for other events."""
    if method == "Runtime.consoleAPICalled":
        text = " ".join(_remote_object_text(a) for a in p.get("args", []))
        frame = (p.get("stackTrace") or {}).get("callFrames") or [{}]
        return ConsoleMessage("console", p.get("type", "log"), text, frame[0].get("url", ""),
                              frame[0].get("lineNumber"))
    if method == "Runtime.exceptionThrown":
        d = p.get("exceptionDetails", {})
        text = (d.get("exception") or {}).get("description") or d.get("text", "exception")
        return ConsoleMessage("exception", "error", text, d.get("url", ""), d.get("lineNumber"))
    if method == "Log.entryAdded":
        e = p.get("entry", {})
        return ConsoleMessage("log", e.get("level", "info"), f"{e.get('source', '')}: {e.get('text', '')}".strip(": "),
                              e.get("url", ""), e.get("lineNumber"))
    return None


class Page:
    """One tab of a :class:`Browser`: navigate, wait, screenshot, click, type, evaluate.

    :attr:`messages` keeps every error and the first :data:`MAX_MESSAGES` other messages
    (a canvas app can log thousands of debug lines); :attr:`requests` every URL asked for."""

    MAX_MESSAGES = 5000

    def __init__(self, browser: Browser, width: int, height: int) -> None:
        self.browser = browser
        self.width, self.height = int(width), int(height)
        self.messages: list[ConsoleMessage] = []
        self.dropped = 0              # messages not kept (beyond MAX_MESSAGES, not errors)
        self.requests: list[str] = []
        self._loaded = 0
        self.target_id = browser.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        self.session = browser.send("Target.attachToTarget", {"targetId": self.target_id, "flatten": True})["sessionId"]
        browser.pipe.add_listener(self._on_event)
        for method in ("Page.enable", "Runtime.enable", "Log.enable", "Network.enable"):
            self.send(method)
        self.set_viewport(self.width, self.height)

    def send(self, method: str, params: dict | None = None, timeout: float = 30.0) -> dict:
        """One DevTools command to this tab."""
        return self.browser.send(method, params, self.session, timeout)

    def _on_event(self, msg: dict) -> None:
        if msg.get("sessionId") != self.session:
            return
        method, p = msg.get("method", ""), msg.get("params", {})
        if method == "Page.loadEventFired":
            self._loaded += 1
        elif method == "Network.requestWillBeSent":
            url = (p.get("request") or {}).get("url")
            if url:
                self.requests.append(url)
        elif (m := _message(method, p)) is not None:
            if m.is_error or len(self.messages) < self.MAX_MESSAGES:
                self.messages.append(m)
            else:
                self.dropped += 1

    @property
    def errors(self) -> list[str]:
        """The error messages so far, one line each (see :attr:`PageShot.errors`)."""
        return [str(m) for m in self.messages if m.is_error]

    def set_viewport(self, width: int, height: int) -> None:
        self.width, self.height = int(width), int(height)
        self.send("Emulation.setDeviceMetricsOverride",
                  {"width": self.width, "height": self.height, "deviceScaleFactor": 1, "mobile": False})

    def goto(self, url: str, timeout: float = 30.0, wait_load: bool = True) -> None:
        """Open ``url`` and (by default) wait for its ``load`` event."""
        before = self._loaded
        res = self.send("Page.navigate", {"url": url}, timeout=timeout)
        if res.get("errorText"):
            raise BrowserError(f"cannot open {url}: {res['errorText']}")
        if wait_load and not self.browser.pipe.wait(lambda: self._loaded > before, timeout):
            raise BrowserError(f"{url} did not finish loading within {timeout:g} s")

    def evaluate(self, expression: str, timeout: float = 30.0) -> Any:
        """The value of a JavaScript expression (promises awaited); raises on an exception."""
        res = self.send("Runtime.evaluate", {"expression": expression, "returnByValue": True,
                                             "awaitPromise": True}, timeout=timeout)
        if "exceptionDetails" in res:
            d = res["exceptionDetails"]
            raise BrowserError(f"JavaScript error: {(d.get('exception') or {}).get('description') or d.get('text')}")
        return res.get("result", {}).get("value")

    def screenshot(self, full_page: bool = False, clip: tuple[int, int, int, int] | None = None,
                   timeout: float = 60.0) -> bytes:
        """A PNG of the viewport, of the whole page (``full_page``), or of ``clip``
        ``(x, y, width, height)`` in CSS pixels."""
        params: dict[str, Any] = {"format": "png"}
        if full_page:
            params["captureBeyondViewport"] = True
            m = self.send("Page.getLayoutMetrics")
            size = m.get("cssContentSize") or m.get("contentSize")
            params["clip"] = {"x": 0, "y": 0, "width": size["width"], "height": size["height"], "scale": 1}
        elif clip is not None:
            x, y, w, h = clip
            params["clip"] = {"x": x, "y": y, "width": w, "height": h, "scale": 1}
        return base64.b64decode(self.send("Page.captureScreenshot", params, timeout=timeout)["data"])

    def mouse_move(self, x: float, y: float) -> None:
        self.send("Input.dispatchMouseEvent", {"type": "mouseMoved", "x": x, "y": y})

    def click(self, x: float, y: float, button: str = "left", delay: float = 0.0) -> None:
        """Move to ``(x, y)`` (CSS pixels of the viewport) and click; ``delay`` seconds
        between the move, the press and the release (for pages that read input once
        a frame, such as canvas apps)."""
        self.mouse_move(x, y)
        for kind in ("mousePressed", "mouseReleased"):
            if delay > 0:
                time.sleep(delay)
            self.send("Input.dispatchMouseEvent", {"type": kind, "x": x, "y": y, "button": button,
                                                   "clickCount": 1})

    def press(self, key: str, code: str | None = None, key_code: int | None = None, modifiers: int = 0) -> None:
        """Press and release a key (DOM ``key``/``code`` names, e.g. ``"Escape"``)."""
        base: dict[str, Any] = {"key": key, "code": code or key, "modifiers": modifiers}
        if key_code is not None:
            base["windowsVirtualKeyCode"] = key_code
        self.send("Input.dispatchKeyEvent", {"type": "keyDown", **base})
        self.send("Input.dispatchKeyEvent", {"type": "keyUp", **base})

    def close(self) -> None:
        self.browser.pipe.remove_listener(self._on_event)
        try:
            self.browser.send("Target.closeTarget", {"targetId": self.target_id}, timeout=5.0)
        except BrowserError:
            pass


def _url_of(path_or_url: str | os.PathLike) -> str:
    s = str(path_or_url)
    if "://" in s or s.startswith(("about:", "data:")):
        return s
    p = Path(s)
    if not p.is_file():
        raise FileNotFoundError(f"no such file: {p}")
    return p.resolve().as_uri()


def render_html(path_or_url: str | os.PathLike, *, width: int = 1280, height: int = 800, timeout: float = 30.0,
                settle: float = 0.3, full_page: bool = False, executable: str | os.PathLike | None = None,
                webgl: bool = False) -> PageShot:
    """Open a local HTML file (or a URL) in headless Chromium, wait for its ``load`` event
    and ``settle`` seconds more, and return its screenshot, messages and requests.

    Raises :class:`FileNotFoundError` for a missing file, :class:`ChromiumNotFound`
    when there is no browser, :class:`BrowserError` when it cannot start or the page
    does not load within ``timeout`` seconds.
    """
    url = _url_of(path_or_url)
    with Browser(executable, width=width, height=height, webgl=webgl) as browser:
        page = browser.new_page()
        page.goto(url, timeout=timeout)
        if settle > 0:
            time.sleep(settle)
        png = page.screenshot(full_page=full_page)
        return PageShot(png, list(page.messages), list(page.requests))
