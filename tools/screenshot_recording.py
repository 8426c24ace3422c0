#!/usr/bin/env python3
"""Screenshots of a Rerun recording as a reader sees it: one PNG per tab of its blueprint.

    python tools/screenshot_recording.py runs/paper_cartesian/paper_cartesian.rrd --out docs/recording

What it does:

1. reads the tabs from the blueprint stored in the .rrd (the root Tabs container's
   children and their names; a recording without tabs gives one screenshot);
2. serves the file with ``rerun --serve-web --bind 127.0.0.1`` on two free loopback
   ports (the web viewer over HTTP, the data over gRPC);
3. opens the viewer in the system's headless Chromium (software WebGL), driven by Playwright
   (its sync API; no browser download), and waits, in real time, until the data has streamed in:
   the page no longer changes and the tab bar shows every tab (15-60 s on 2 cores);
4. hides the side and time panels (``--panels show`` keeps them), then for each tab
   clicks its title in the tab bar, found on the screenshot (the viewer draws on a
   canvas: there is no DOM to query), waits until the page is still again, and saves
   ``<out>/<rrd stem>_<NN>_<tab>.png`` (``--scale`` and ``--colors`` make them smaller; the
   README's pictures: ``--viewport 2000x1200 --scale 0.75 --colors 256``, wide enough for the
   plots' time labels, about 60 KB each);
5. stops the browser and the server (also on an error, Ctrl-C or SIGTERM).

Needs Chromium (Debian: ``apt-get install -y chromium``; or ``--chromium PATH`` /
``$ATLS_CHROMIUM``), Playwright (``pip install playwright``, in atls's test extras; never
``playwright install``: the system Chromium is used), Pillow (installed with matplotlib) and
the ``rerun`` command of rerun-sdk (installed with atls).  A development tool: it is not part
of the atls package.

Exit status: 0 every tab saved, 1 the viewer did not load or a tab could not be
selected (a ``*_debug.png`` of the page is saved), 2 bad arguments, 3 Chromium, Playwright
or rerun missing, 130 interrupted.
"""

from __future__ import annotations

import argparse
import importlib.util
import io
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # imported in run(): a missing Playwright is exit status 3, not a traceback
    from playwright.sync_api import Page

EXIT_FAILED, EXIT_USAGE, EXIT_MISSING, EXIT_INTERRUPTED = 1, 2, 3, 130

# Where the viewer (Rerun 0.41, web) draws its controls, in CSS pixels.
TOP_BAR_Y = 17                     # the top bar's icon row
PANEL_TOGGLES_FROM_RIGHT = {"blueprint": 80, "time": 52, "selection": 24}
TAB_BAND = (28, 110)               # rows searched for the tab bar (below the top bar)
CLICK_DELAY = 0.15                 # between move, press and release: the viewer reads input once a frame
TAB_GAP = 10                       # a gap of at least this many columns separates two tabs

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
INSTALL_HINT = ("install it with `apt-get install -y chromium` (Debian/Ubuntu), or pass --chromium PATH "
                "or set $ATLS_CHROMIUM")
# Playwright adds its own headless defaults (no sandbox, no first run, no component updates...);
# these keep the browser off the network and give the viewer software WebGL.
CHROMIUM_FLAGS = ("--disable-background-networking", "--disable-quic", "--disable-sync",
                  "--use-angle=swiftshader", "--enable-unsafe-swiftshader")


class Failure(RuntimeError):
    """The run failed; the message says why (exit status 1)."""


class Missing(RuntimeError):
    """A program the script needs is not installed (exit status 3)."""


def find_chromium(explicit: str | None = None) -> str | None:
    """The Chromium executable: ``explicit``, else ``$ATLS_CHROMIUM``, else the first of
    :data:`CHROMIUM_NAMES` on ``PATH``; ``None`` when there is none."""
    wanted = explicit or os.environ.get("ATLS_CHROMIUM")
    if wanted:
        return shutil.which(wanted)
    return next((p for p in map(shutil.which, CHROMIUM_NAMES) if p), None)


# --- the recording's tabs --------------------------------------------------------------


_TABS_KIND = 1  # ContainerKind: 1 Tabs, 2 Horizontal, 3 Vertical, 4 Grid


def recording_tabs(rrd: Path) -> tuple[list[str], str]:
    """The titles of the tabs of the blueprint stored in ``rrd`` (``[]`` when its root
    is not a Tabs container), and the recording's application id."""
    from rerun.chunk import RrdReader

    try:
        reader = RrdReader(rrd)
        blueprints = reader.blueprints()
        recordings = reader.recordings()
    except Exception as e:  # not an .rrd, truncated...
        raise Failure(f"cannot read {rrd}: {e}") from e
    app_id = recordings[0].application_id if recordings else ""
    if not blueprints:
        return [], app_id
    latest: dict[str, dict] = {}   # entity path -> component -> (blueprint time, value)
    for chunk in reader.stream(store=blueprints[0]):
        batch = chunk.to_record_batch()
        path = str(chunk.entity_path).strip("/")
        names = [n for n in batch.schema.names if ":" in n]
        order = batch.column("blueprint").to_pylist() if "blueprint" in batch.schema.names else None
        comp = latest.setdefault(path, {})
        for row in range(batch.num_rows):
            when = order[row] if order is not None and order[row] is not None else -1
            for n in names:
                v = batch.column(n)[row].as_py()
                key = n.split(":", 1)[1]
                if v and (key not in comp or when >= comp[key][0]):
                    comp[key] = (when, v)

    def get(path: str, key: str):
        v = latest.get(path, {}).get(key)
        return v[1][0] if v and v[1] else None

    root = get("viewport", "root_container")
    if root is None:
        return [], app_id
    if isinstance(root, (bytes, list)) and len(root) == 16:
        root = str(uuid.UUID(bytes=bytes(root)))
    root_path = f"container/{root}"
    if get(root_path, "container_kind") != _TABS_KIND:
        return [], app_id
    titles = []
    children = latest.get(root_path, {}).get("contents", (0, []))[1]
    for i, child in enumerate(children):
        title = get(str(child).strip("/"), "display_name")
        titles.append(str(title) if title else f"tab{i + 1}")
    return titles, app_id


# --- the server ------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def find_rerun(explicit: str | None) -> str:
    if explicit:
        p = shutil.which(explicit)
        if p is None:
            raise Missing(f"rerun: {explicit} was not found")
        return p
    beside = Path(sys.executable).with_name("rerun")  # the virtual environment's own
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    p = shutil.which("rerun")
    if p is None:
        raise Missing("the `rerun` command was not found: install the Rerun SDK "
                      "(`pip install 'rerun-sdk>=0.41,<0.42'`, which atls depends on) "
                      "or pass --rerun PATH")
    return p


class RerunServer:
    """``rerun --serve-web --bind 127.0.0.1`` on free ports, in its own process group."""

    def __init__(self, rerun: str, rrd: Path, workdir: Path, start_timeout: float = 60.0, tries: int = 3):
        self.proc: subprocess.Popen | None = None
        self.log_path = workdir / "rerun.log"
        last = ""
        for _ in range(tries):
            self.grpc_port, self.web_port = free_port(), free_port()
            if self.grpc_port == self.web_port:
                continue
            cmd = [rerun, "--serve-web", "--bind", "127.0.0.1", "--port", str(self.grpc_port),
                   "--web-viewer-port", str(self.web_port), str(rrd)]
            env = dict(os.environ, RERUN="on")
            with open(self.log_path, "wb") as log:
                self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                             start_new_session=True, env=env)
            if self._wait_ready(start_timeout):
                return
            last = self.log_tail()
            self.stop()
        raise Failure(f"`rerun --serve-web` did not start:\n{last}")

    @property
    def viewer_url(self) -> str:
        data = f"rerun+http://127.0.0.1:{self.grpc_port}/proxy"
        return f"http://127.0.0.1:{self.web_port}/?url={urllib.request.quote(data, safe='')}"

    def _wait_ready(self, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.proc is None or self.proc.poll() is not None:
                return False
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{self.web_port}/", timeout=2) as r:
                    web_ok = r.status == 200
                with socket.create_connection(("127.0.0.1", self.grpc_port), timeout=2):
                    pass
                if web_ok:
                    return True
            except (OSError, urllib.error.URLError):
                pass
            time.sleep(0.3)
        return False

    def log_tail(self, n: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors="replace")
        except OSError:
            return ""
        text = re.sub(r"\x1b\[[0-9;]*m", "", text)
        return "\n".join(text.splitlines()[-n:])

    def stop(self) -> None:
        proc, self.proc = self.proc, None
        if proc is None:
            return
        for sig, wait in ((signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if proc.poll() is not None:
                break
            try:
                os.killpg(proc.pid, sig)
            except (ProcessLookupError, PermissionError):
                break
            try:
                proc.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                pass


# --- reading the canvas ----------------------------------------------------------------

def ink_rows(png: bytes, threshold: int = 90) -> list[str]:
    """Per row of ``png``, a string with "1" where the pixel differs from the picture's most
    common colour (its background) by more than ``threshold`` (sum over R, G, B)."""
    import numpy as np
    from PIL import Image

    with Image.open(io.BytesIO(png)) as im:
        rgb = np.asarray(im.convert("RGB"), dtype=np.int16)
    colours, counts = np.unique(rgb.reshape(-1, 3), axis=0, return_counts=True)
    ink = np.abs(rgb - colours[counts.argmax()]).sum(axis=2) > threshold
    return [row.tobytes().decode("ascii") for row in ink.astype(np.uint8) + ord("0")]


@dataclass(frozen=True)
class Segment:
    x0: int
    x1: int
    y: int

    @property
    def center(self) -> tuple[float, float]:
        return (self.x0 + self.x1) / 2, self.y


def tab_titles_on_screen(page: Page) -> list[Segment]:
    """The titles drawn in the tab bar, left to right.

    In the band below the top bar: columns inked in most rows are panel borders; the
    widest stretch between them is the viewport (with the side panels shown or not);
    below the top bar, the first line of text is the tab bar, cut into titles where at least
    :data:`TAB_GAP` empty columns separate them."""
    return find_tab_titles(tab_band(page))


def tab_band(page: Page) -> list[str]:
    y0, y1 = TAB_BAND
    return ink_rows(page.screenshot(clip=_clip(0, y0, page.viewport_size["width"], y1 - y0)))


def _clip(x: float, y: float, width: float, height: float) -> dict[str, float]:
    return {"x": x, "y": y, "width": width, "height": height}


def click(page: Page, x: float, y: float) -> None:
    """Move, press and release with :data:`CLICK_DELAY` between them: the viewer reads its
    input once a frame and misses a press and release that fall into one frame."""
    page.mouse.move(x, y)
    page.wait_for_timeout(CLICK_DELAY * 1000)
    page.mouse.click(x, y, delay=CLICK_DELAY * 1000)


def find_tab_titles(rows: list[str], y0: int = TAB_BAND[0]) -> list[Segment]:
    """:func:`tab_titles_on_screen` on an ink mask (one string of 0/1 per row)."""
    found = _viewport_and_rows(rows, y0)
    if found is None:
        return []
    (lo, hi), rows, y0 = found
    return _titles(rows, y0, lo, hi)


def viewport_columns(rows: list[str]) -> tuple[int, int] | None:
    """``(first, end)`` columns of the viewport between the side panels (all columns when
    both are hidden), from the tab band's ink mask."""
    found = _viewport_and_rows(rows, 0)
    return None if found is None else found[0]


def _viewport_and_rows(rows: list[str], y0: int):
    if not rows:
        return None
    width = len(rows[0])
    # Start below the top bar's bottom border (a row inked across the width).
    for i, r in enumerate(rows[: len(rows) // 2]):
        if r.count("1") >= 0.9 * width:
            rows, y0 = rows[i + 1:], y0 + i + 1
            break
    height = len(rows)
    col_ink = [sum(r[x] == "1" for r in rows) for x in range(width)]
    borders = [x for x in range(width) if col_ink[x] >= 0.8 * height]
    edges = [-1, *borders, width]
    lo, hi = max(zip(edges, edges[1:]), key=lambda e: e[1] - e[0])
    lo, hi = lo + 1, hi                      # the viewport's columns: lo .. hi-1
    if hi - lo < 50:
        return None
    return (lo, hi), rows, y0


def _titles(rows: list[str], y0: int, lo: int, hi: int) -> list[Segment]:
    counts = [r[lo:hi].count("1") for r in rows]
    line: list[int] = []
    for i, n in enumerate(counts):
        if 0 < n < 0.6 * (hi - lo):          # text, not a horizontal border or a filled bar
            if line and i - line[-1] > 2:    # a new line of text starts
                if len(line) >= 5:
                    break
                line = []
            line.append(i)
        elif line and i - line[-1] > 2 and len(line) >= 5:
            break
    if len(line) < 5:
        return []
    top, bottom = line[0], line[-1]
    cols = [any(rows[r][x] == "1" for r in range(top, bottom + 1)) for x in range(lo, hi)]
    segs, start, end, gap = [], None, 0, 0
    for x, ink in enumerate(cols + [False] * (TAB_GAP + 1)):
        if ink:
            if start is None:
                start = x
            gap, end = 0, x
        elif start is not None:
            gap += 1
            if gap >= TAB_GAP:
                segs.append(Segment(lo + start, lo + end, y0 + (top + bottom) // 2))
                start = None
    return segs


# --- waiting ---------------------------------------------------------------------------


def wait_still(page: Page, timeout: float, interval: float, needed: int, min_wait: float = 0.0,
               ready=lambda: True) -> bool:
    """Wait until ``needed`` screenshots ``interval`` seconds apart are identical (and
    ``ready()`` holds); False on timeout."""
    start = time.monotonic()
    last, same = None, 0
    while time.monotonic() - start < timeout:
        page.wait_for_timeout(interval * 1000)   # not time.sleep: the page's events keep flowing
        # Only compared, never saved: a JPEG is quicker to encode, and equal frames give equal bytes.
        shot = page.screenshot(type="jpeg", quality=60, timeout=60_000)
        same = same + 1 if shot == last else 0
        last = shot
        if same >= needed - 1 and time.monotonic() - start >= min_wait and ready():
            return True
    return False


def hide_panels(page: Page, width: int, debug) -> None:
    """Collapse the blueprint, time and selection panels with their top-bar buttons,
    checking each: the side panels by where the viewport's columns begin and end, the
    time panel by a change of the page (the pointer parked away from the buttons)."""
    park = (width * 0.3, TOP_BAR_Y)      # an empty stretch of the top bar: no tooltip

    def side_hidden(panel: str) -> bool:
        cols = viewport_columns(tab_band(page))
        if cols is None:
            return False
        return cols[0] <= 5 if panel == "blueprint" else cols[1] >= width - 5

    for panel, x in PANEL_TOGGLES_FROM_RIGHT.items():
        for _ in range(3):
            page.mouse.move(*park)
            wait_still(page, 10.0, 0.5, 2)
            if panel != "time" and side_hidden(panel):
                break
            before = page.screenshot()
            click(page, width - x, TOP_BAR_Y)
            page.mouse.move(*park)
            wait_still(page, 10.0, 0.5, 2)
            if panel == "time" and page.screenshot() != before:
                break
            if panel != "time" and side_hidden(panel):
                break
        else:
            raise debug(f"could not hide the {panel} panel")


def slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", s).strip("_") or "tab"


# --- the whole run ---------------------------------------------------------------------


def parse_size(s: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` in CSS pixels, 400x300 to 8000x8000."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", s)
    if not m or not (400 <= int(m[1]) <= 8000 and 300 <= int(m[2]) <= 8000):
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT (400x300 to 8000x8000), got {s!r}")
    return int(m[1]), int(m[2])


def parse_scale(s: str) -> float:
    """A factor in (0, 1] for the saved pictures."""
    try:
        v = float(s)
    except ValueError:
        v = -1.0
    if not 0.1 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a factor from 0.1 to 1, got {s!r}")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="screenshot_recording.py",
        description="Serve a Rerun recording on 127.0.0.1, open it in headless Chromium and save "
                    "a PNG screenshot of each tab of its blueprint.",
        epilog="Exit status: 0 done, 1 failed (a *_debug.png shows the page), 2 bad arguments, "
               "3 Chromium or rerun missing, 130 interrupted.")
    p.add_argument("rrd", type=Path, help="the .rrd recording")
    p.add_argument("--out", type=Path, default=Path("screenshots"),
                   help="folder for the PNG files (default: ./screenshots); files are "
                        "<rrd stem>_<NN>_<tab>.png")
    p.add_argument("--timeout", type=float, default=240.0,
                   help="seconds to wait for the viewer to load the data (default: 240)")
    p.add_argument("--tab-timeout", type=float, default=60.0,
                   help="seconds to wait for one tab to settle after its click (default: 60)")
    p.add_argument("--viewport", type=parse_size, default=(1600, 1000), metavar="WxH",
                   help="browser viewport in CSS pixels (default: 1600x1000)")
    p.add_argument("--scale", type=parse_scale, default=1.0, metavar="F",
                   help="scale the saved pictures by F, 0.1 to 1 (default: 1, the viewport's size)")
    p.add_argument("--colors", type=int, default=0, metavar="N",
                   help="reduce the saved pictures to N colours (2 to 256) with Pillow, installed with "
                        "matplotlib: a third of the size for plots (default: 0, keep every colour)")
    p.add_argument("--tabs", default=None, metavar="a,b,...",
                   help="only these tabs (titles or 1-based numbers; default: all)")
    p.add_argument("--panels", choices=("hide", "show"), default="hide",
                   help="hide the viewer's side and time panels for larger views, or show them (default: hide)")
    p.add_argument("--interval", type=float, default=2.0,
                   help="seconds between the screenshots compared to tell that the page is still (default: 2)")
    p.add_argument("--chromium", default=None, metavar="PATH", help="Chromium executable (default: "
                   "$ATLS_CHROMIUM, else chromium on PATH)")
    p.add_argument("--rerun", default=None, metavar="PATH",
                   help="rerun executable (default: the one beside this Python, else on PATH)")
    p.add_argument("-q", "--quiet", action="store_true", help="print only the files written (default: progress "
                   "on stderr)")
    return p


def rescale(png: bytes, scale: float) -> bytes:
    """``png`` scaled by ``scale`` (Lanczos: the plots' thin lines and small labels stay legible)."""
    from PIL import Image

    with Image.open(io.BytesIO(png)) as im:
        size = (max(1, round(im.width * scale)), max(1, round(im.height * scale)))
        out = im.convert("RGB").resize(size, Image.Resampling.LANCZOS)
    buf = io.BytesIO()
    out.save(buf, format="PNG")
    return buf.getvalue()


def reduce_colors(png: bytes, colors: int) -> bytes:
    """``png`` with at most ``colors`` colours (an 8-bit palette): plots have few colours and
    compress to a third.  Octree quantization, not median cut: median cut merged the robot's
    orange carriage into the red of the paths; no dithering, which would add noise to flat areas."""
    from PIL import Image

    with Image.open(io.BytesIO(png)) as im:
        out = im.convert("RGB").quantize(colors=colors, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
    buf = io.BytesIO()
    out.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def wanted_tabs(spec: str | None, titles: list[str], rrd: Path) -> list[int]:
    """The 0-based tabs ``--tabs`` asks for (titles or 1-based numbers); all by default."""
    if not spec:
        return list(range(len(titles))) if titles else [0]
    wanted = []
    for item in (s.strip() for s in spec.split(",") if s.strip()):
        if item.isdigit() and 1 <= int(item) <= max(1, len(titles)):
            wanted.append(int(item) - 1)
        elif item in titles:
            wanted.append(titles.index(item))
        else:
            raise Failure(f"--tabs: no tab {item!r} in {rrd} (tabs: {', '.join(titles) or 'none'})")
    return wanted


class Session:
    """The viewer open in a page: waiting for it, finding its tabs, clicking them, saving them."""

    def __init__(self, args: argparse.Namespace, page: Page, server: RerunServer, titles: list[str], say) -> None:
        self.args, self.page, self.server, self.titles, self.say = args, page, server, titles, say
        self.width, self.height = args.viewport
        self.segs: list[Segment] = []
        self.errors: list[str] = []
        page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: self.errors.append(str(e)))

    def debug(self, why: str) -> Failure:
        """A failure that names the page as it was (saved beside the pictures) and rerun's last words."""
        path = self.args.out / f"{slug(self.args.rrd.stem)}_debug.png"
        from playwright.sync_api import Error as PlaywrightError

        try:
            self.page.screenshot(path=path)
            where = f" (the page as it was: {path})"
        except PlaywrightError:
            where = ""
        return Failure(f"{why}{where}\nrerun said:\n{self.server.log_tail(5)}")

    def wait_loaded(self) -> None:
        """Until the data has streamed in: the page is still and the tab bar shows every tab."""
        t0 = time.monotonic()
        self.page.goto(self.server.viewer_url, timeout=60_000)
        self.say("waiting for the data to stream in ...")

        def all_tabs_drawn() -> bool:
            return not self.titles or len(tab_titles_on_screen(self.page)) >= len(self.titles)

        if not wait_still(self.page, self.args.timeout, self.args.interval, 3, min_wait=8.0, ready=all_tabs_drawn):
            raise self.debug(f"the viewer did not finish loading {self.args.rrd.name} within {self.args.timeout:g} s")
        self.say(f"loaded in {time.monotonic() - t0:.0f} s")

    def find_tabs(self) -> None:
        """Where the titles are, read once while none is highlighted (the highlight of a
        clicked tab can bridge the gap to its neighbours)."""
        if not self.titles:
            return
        end = time.monotonic() + self.args.tab_timeout
        while len(self.segs) != len(self.titles) and time.monotonic() < end:
            self.segs = tab_titles_on_screen(self.page)
            if len(self.segs) != len(self.titles):
                self.page.wait_for_timeout(1000)
        if len(self.segs) != len(self.titles):
            raise self.debug(f"found {len(self.segs)} titles in the tab bar, expected {len(self.titles)} "
                             f"({', '.join(self.titles)}); a wider --viewport may help")

    def select(self, i: int) -> None:
        """Click tab ``i``'s title until the tab bar changes (a click the viewer missed in a busy
        frame is repeated), then the empty end of the tab bar: that clears the selection frame
        the click drew around the tab and moves the pointer off the views."""
        band = _clip(0, TAB_BAND[0], self.width, TAB_BAND[1] - TAB_BAND[0])
        for _ in range(3):
            before = self.page.screenshot(clip=band)
            click(self.page, *self.segs[i].center)
            self.page.wait_for_timeout(300)
            click(self.page, min(self.width - 5, self.segs[-1].x1 + 60), self.segs[-1].y)
            self.page.wait_for_timeout(500)
            if self.page.screenshot(clip=band) != before:
                return
        raise self.debug(f"clicking tab {self.titles[i]!r} at {self.segs[i].center} changed nothing")

    def shoot(self, i: int) -> Path:
        """Select tab ``i``, wait until it is drawn, save it (scaled by ``--scale``)."""
        name = self.titles[i] if self.titles else "viewport"
        if self.titles:
            self.select(i)
        else:
            self.page.mouse.move(self.width - 5, TOP_BAR_Y + 20)
        if not wait_still(self.page, self.args.tab_timeout, self.args.interval, 2):
            self.say(f"  tab {name}: still changing after {self.args.tab_timeout:g} s, saved as it was")
        path = self.args.out / f"{slug(self.args.rrd.stem)}_{i + 1:02d}_{slug(name)}.png"
        png = self.page.screenshot(timeout=60_000)
        if self.args.scale != 1.0:
            png = rescale(png, self.args.scale)
        path.write_bytes(reduce_colors(png, self.args.colors) if self.args.colors else png)
        self.say(f"  wrote {path}")
        return path

    def report_errors(self) -> None:
        # The viewer asks the internet for a font and for its latest release; on a closed
        # network both fail (ERR_NAME_NOT_RESOLVED, "Failed to fetch"): not worth a word.
        errors = [m for m in self.errors if "ERR_NAME_NOT_RESOLVED" not in m]
        if errors:
            self.say(f"note: the page reported {len(errors)} console error(s) (its own requests to the "
                     f"internet fail on a closed network); first: {errors[0].splitlines()[0][:200]}")


def run(args: argparse.Namespace) -> list[Path]:
    """Every wanted tab of ``args.rrd`` saved as a PNG; the files written."""
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, file=sys.stderr, flush=True))
    rrd: Path = args.rrd
    if not rrd.is_file():
        raise Failure(f"no such file: {rrd}")
    chromium = find_chromium(args.chromium)
    if chromium is None:
        raise Missing(f"Chromium was not found: {INSTALL_HINT}")
    rerun = find_rerun(args.rerun)
    if args.colors and not 2 <= args.colors <= 256:
        raise Failure(f"--colors: expected 2 to 256, got {args.colors}")
    if importlib.util.find_spec("PIL") is None:
        raise Missing("Pillow is missing (pip install pillow; matplotlib installs it)")
    if importlib.util.find_spec("playwright") is None:
        raise Missing("Playwright is missing: pip install playwright (or atls's test extras); "
                      "no `playwright install`: the system Chromium is used")
    titles, app_id = recording_tabs(rrd)
    wanted = wanted_tabs(args.tabs, titles, rrd)
    say(f"{rrd}: application {app_id or '?'}, "
        + (f"{len(titles)} tabs: {', '.join(titles)}" if titles else "no tabs (one screenshot)"))
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="atls-shots-") as tmp:
        server = RerunServer(rerun, rrd.resolve(), Path(tmp))
        try:
            say(f"serving on 127.0.0.1 (web {server.web_port}, gRPC {server.grpc_port}); starting {chromium}")
            written = shoot_all(args, chromium, server, titles, wanted, say)
        finally:
            server.stop()
    return written


def shoot_all(args: argparse.Namespace, chromium: str, server: RerunServer, titles: list[str],
              wanted: list[int], say) -> list[Path]:
    """The viewer of ``server`` opened in ``chromium``, the ``wanted`` tabs saved; Playwright
    closes the browser when the block ends, also on an error or an interrupt."""
    from playwright.sync_api import sync_playwright

    width, height = args.viewport
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium, headless=True, args=list(CHROMIUM_FLAGS))
        page = browser.new_page(viewport={"width": width, "height": height}, device_scale_factor=1)
        session = Session(args, page, server, titles, say)
        session.wait_loaded()
        if args.panels == "hide":
            hide_panels(page, width, session.debug)
        session.find_tabs()
        written = [session.shoot(i) for i in wanted]
        session.report_errors()
        browser.close()
    return written


def _playwright_error() -> type[Exception]:
    """Playwright's error (a browser that died, a timeout), or :class:`Failure` without Playwright."""
    try:
        from playwright.sync_api import Error
    except ImportError:
        return Failure
    return Error


def main(argv: list[str] | None = None) -> int:
    """The command line; the exit status (see the module's docstring)."""
    args = build_parser().parse_args(argv)

    def on_term(signum, frame):
        raise KeyboardInterrupt

    # SIGTERM and SIGHUP end the run as Ctrl-C does: the browser and the server are stopped.
    old = {s: signal.signal(s, on_term) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        files = run(args)
    except KeyboardInterrupt:
        print("screenshot_recording: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Missing as e:
        print(f"screenshot_recording: {e}", file=sys.stderr)
        return EXIT_MISSING
    except (Failure, OSError, _playwright_error()) as e:
        print(f"screenshot_recording: error: {e}", file=sys.stderr)
        return EXIT_FAILED
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if args.quiet:
        for f in files:
            print(f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
