"""atls.browser and atls.chromium: a local HTML file in headless Chromium, its screenshot, its
console errors and its requests; atls.png reads the screenshot back.

The tests that start a browser skip when Chromium is not installed
(``apt-get install -y chromium``, or ``$ATLS_CHROMIUM``); the others run everywhere."""

from __future__ import annotations

import os
import struct
import zlib

import pytest

from atls.browser import Browser, BrowserError, ChromiumNotFound, PageShot, find_chromium, render_html
from atls.png import png_pixels, png_size

needs_chromium = pytest.mark.skipif(
    find_chromium() is None,
    reason="Chromium is not installed (apt-get install -y chromium, or set ATLS_CHROMIUM to its executable)")

CLEAN = """<!doctype html>
<html><head><meta charset="utf-8"><title>report</title>
<style>body{margin:0;background:#fff} #box{position:absolute;left:0;top:0;width:100px;height:50px;background:#ff0000}</style>
</head><body><div id="box"></div><table id="leaderboard"><tr><td>atls</td></tr></table>
<script>console.log("rendered"); console.warn("only a warning");</script></body></html>
"""

BROKEN = """<!doctype html>
<html><head><meta charset="utf-8"><title>broken</title></head><body><p>broken</p>
<script>
console.error("leaderboard missing", 42);
Promise.reject(new Error("rejected on purpose"));
setTimeout(function () { undefinedFunction(); }, 0);
</script></body></html>
"""


@needs_chromium
def test_clean_page_has_no_errors_and_a_screenshot(tmp_path):
    page = tmp_path / "report.html"
    page.write_text(CLEAN)
    shot = render_html(page, width=320, height=200)
    assert shot.errors == []
    assert png_size(shot.png) == (320, 200)
    w, h, rows = png_pixels(shot.png)
    assert (w, h) == (320, 200)
    assert rows[10][3 * 10:3 * 10 + 3] == b"\xff\x00\x00"        # inside the red box
    assert rows[100][3 * 300:3 * 300 + 3] == b"\xff\xff\xff"     # the white page
    levels = {(m.source, m.level, m.text) for m in shot.messages}
    assert ("console", "log", "rendered") in levels
    assert ("console", "warning", "only a warning") in levels
    assert shot.external_requests == []
    assert shot.requests[0].startswith("file://")


@needs_chromium
def test_console_errors_and_uncaught_exceptions_are_reported(tmp_path):
    page = tmp_path / "broken.html"
    page.write_text(BROKEN)
    shot = render_html(page, width=320, height=200, settle=0.5)
    text = "\n".join(shot.errors)
    assert len(shot.errors) == 3, text
    assert "leaderboard missing 42" in text
    assert "rejected on purpose" in text
    assert "undefinedFunction is not defined" in text
    assert png_size(shot.png) == (320, 200)


@needs_chromium
def test_requests_outside_the_file_are_listed(tmp_path):
    page = tmp_path / "net.html"
    # Port 9 on the loopback address: refused at once, nothing leaves the machine.
    page.write_text('<!doctype html><img src="http://127.0.0.1:9/logo.png"><p>x</p>')
    shot = render_html(page, width=200, height=100, settle=0.5)
    assert shot.external_requests == ["http://127.0.0.1:9/logo.png"]
    assert any("logo.png" in e for e in shot.errors), shot.errors   # the failed load


@needs_chromium
def test_browser_pages_clicks_and_clean_shutdown(tmp_path):
    page_file = tmp_path / "click.html"
    page_file.write_text('<!doctype html><body style="margin:0">'
                         '<button id="b" style="width:100px;height:40px" '
                         'onclick="document.title=\'clicked\'">go</button></body>')
    with Browser(width=300, height=200) as browser:
        pid = browser.pid
        page = browser.new_page()
        page.goto(page_file.as_uri())
        assert page.evaluate("document.title") == ""
        page.click(50, 20)
        assert page.evaluate("document.title") == "clicked"
        assert page.evaluate("1 + 2") == 3
        with pytest.raises(BrowserError, match="JavaScript error"):
            page.evaluate("nope()")
        with pytest.raises(BrowserError, match="cannot open|did not finish"):
            page.goto("http://127.0.0.1:9/", timeout=10)
    with pytest.raises(ProcessLookupError):    # the browser and all its helpers are gone
        os.killpg(pid, 0)


def test_missing_chromium_is_a_clear_error(tmp_path):
    with pytest.raises(ChromiumNotFound, match="apt-get install"):
        Browser(tmp_path / "no-such-chromium")


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError):
        render_html(tmp_path / "absent.html")


def test_find_chromium_honours_the_environment(tmp_path, monkeypatch):
    fake = tmp_path / "my-chrome"
    fake.write_text("#!/bin/sh\n")
    fake.chmod(0o755)
    monkeypatch.setenv("ATLS_CHROMIUM", str(fake))
    assert find_chromium() == str(fake)
    monkeypatch.setenv("ATLS_CHROMIUM", str(tmp_path / "absent"))
    assert find_chromium() is None


def _png(width: int, height: int, rows: list[bytes], ctype: int, filters: list[int]) -> bytes:
    """A PNG written by hand: each row already filtered with ``filters[y]``."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    raw = b"".join(bytes([f]) + r for f, r in zip(filters, rows))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, ctype, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def test_png_pixels_undoes_the_filters():
    """RGBA rows filtered with "up" and "sub": the alpha bytes must not leak into the next row."""
    row0 = bytes([10, 20, 30, 255, 40, 50, 60, 128])
    up = bytes([1, 1, 1, 0, 2, 2, 2, 0])                      # row 1 = row 0 + (1, 1, 1, 0, 2, 2, 2, 0)
    sub = bytes([5, 5, 5, 255, 1, 1, 1, 0])                   # row 2: second pixel = first + 1
    png = _png(2, 3, [row0, up, sub], ctype=6, filters=[0, 2, 1])
    w, h, rows = png_pixels(png)
    assert (w, h) == (2, 3) and png_size(png) == (2, 3)
    assert rows[0] == bytes([10, 20, 30, 40, 50, 60])
    assert rows[1] == bytes([11, 21, 31, 42, 52, 62])
    assert rows[2] == bytes([5, 5, 5, 6, 6, 6])
    with pytest.raises(ValueError):
        png_pixels(b"GIF89a")


def test_page_shot_sorts_requests_and_errors():
    from atls.browser import ConsoleMessage

    shot = PageShot(b"", [ConsoleMessage("console", "warning", "w"), ConsoleMessage("exception", "error", "boom",
                                                                                    "file:///r.html", 4)],
                    ["file:///r.html", "data:image/png;base64,xx", "blob:null/1", "https://cdn.example/x.js"])
    assert shot.errors == ["[exception error] boom (file:///r.html:5)"]
    assert shot.external_requests == ["https://cdn.example/x.js"]
