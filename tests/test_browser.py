"""The browser the tests look at pages with: pytest-playwright driving the system Chromium
(tests/conftest.py's ``browser_type_launch_args``), and :class:`conftest.PageWatch`, which the
page checks (tests/test_bench.py's report) rely on to see a page's errors and requests.

Each test skips when Chromium is not installed (``apt-get install -y chromium``, or
``$ATLS_CHROMIUM``)."""

from __future__ import annotations

import io
import subprocess

from PIL import Image

from conftest import SYSTEM_CHROMIUM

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


def test_playwright_drives_the_system_chromium(browser):
    """The version Playwright reports is the system executable's, not a downloaded browser's."""
    said = subprocess.run([SYSTEM_CHROMIUM, "--version"], capture_output=True, text=True, timeout=60).stdout
    assert browser.browser_type.name == "chromium"
    assert browser.version and browser.version in said, (browser.version, said)


def test_clean_page_has_no_errors_and_a_screenshot(page, page_watch, tmp_path):
    file = tmp_path / "report.html"
    file.write_text(CLEAN)
    page.set_viewport_size({"width": 320, "height": 200})
    page.goto(file.as_uri())
    with Image.open(io.BytesIO(page.screenshot())) as im:
        shot = im.convert("RGB")
    assert shot.size == (320, 200)
    assert shot.getpixel((10, 10)) == (255, 0, 0)       # inside the red box
    assert shot.getpixel((300, 100)) == (255, 255, 255)  # the white page
    assert page_watch.errors == []                       # a log and a warning are no errors
    assert page_watch.requests == [file.as_uri()] and page_watch.external_requests == []


def test_console_errors_and_uncaught_exceptions_are_caught(page, page_watch, tmp_path):
    file = tmp_path / "broken.html"
    file.write_text(BROKEN)
    page.goto(file.as_uri())
    page.wait_for_function("() => true")   # one more round trip: the timer's exception has fired
    page.wait_for_timeout(200)
    text = "\n".join(page_watch.errors)
    assert len(page_watch.errors) == 3, text
    assert "console: leaderboard missing 42" in text
    assert "rejected on purpose" in text
    assert "undefinedFunction is not defined" in text


def test_requests_outside_the_file_are_listed(page, page_watch, tmp_path):
    file = tmp_path / "net.html"
    # Port 9 on the loopback address: refused at once, nothing leaves the machine.
    file.write_text('<!doctype html><img src="http://127.0.0.1:9/logo.png"><p>x</p>')
    page.goto(file.as_uri())
    assert page_watch.external_requests == ["http://127.0.0.1:9/logo.png"]
    assert any("failed load: http://127.0.0.1:9/logo.png" in e for e in page_watch.errors), page_watch.errors
