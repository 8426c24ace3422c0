"""tools/screenshot_recording.py: the parts that need no browser (the tabs read from the
.rrd, the tab titles found on an ink mask, the errors for missing programs), and one real run:
a recording served by ``rerun --serve-web``, opened in the system Chromium through Playwright."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest
import rerun as rr

from atls.outputs.recording import TIMELINE, build_blueprint

SCRIPT = Path(__file__).resolve().parents[1] / "tools" / "screenshot_recording.py"


@pytest.fixture(scope="module")
def shots():
    spec = importlib.util.spec_from_file_location("screenshot_recording", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod          # dataclasses look their module up there
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop(spec.name, None)


@pytest.fixture(scope="module")
def tiny_rrd(tmp_path_factory):
    path = tmp_path_factory.mktemp("rrd") / "tiny.rrd"
    rec = rr.RecordingStream("atls_tiny", recording_id=str(uuid.uuid4()))
    rec.save(path, default_blueprint=build_blueprint(["first run", "second"], with_plane=False))
    t = np.linspace(0.0, 1.0, 11)
    rec.send_columns("runs/first run/error", indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                     columns=rr.Scalars.columns(scalars=t))
    rec.flush()
    rec.disconnect()
    return path


def test_tabs_come_from_the_stored_blueprint(shots, tiny_rrd):
    titles, app_id = shots.recording_tabs(tiny_rrd)
    assert titles == ["first run", "second", "compare"]
    assert app_id == "atls_tiny"


def test_not_a_recording_is_a_failure(shots, tmp_path):
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"not an rrd")
    with pytest.raises(shots.Failure):
        shots.recording_tabs(bad)


def mask(width: int, height: int, boxes) -> list[str]:
    rows = [["0"] * width for _ in range(height)]
    for x0, x1, y0, y1 in boxes:
        for y in range(y0, y1):
            for x in range(x0, x1):
                rows[y][x] = "1"
    return ["".join(r) for r in rows]


def test_tab_titles_on_an_ink_mask(shots):
    width = 400
    boxes = [(0, width, 5, 6),                      # the top bar's bottom border
             (10, 20, 14, 24), (24, 70, 14, 24),    # icon and title of tab 1 (4 columns apart)
             (90, 100, 14, 24), (104, 140, 14, 24),
             (160, 170, 14, 24), (174, 230, 14, 24),
             (5, 120, 40, 50)]                      # the views' titles, a line further down
    boxes += [(300, 301, 6, 60)]                    # a panel border, top to bottom
    segs = shots.find_tab_titles(mask(width, 60, boxes), y0=100)
    assert [(s.x0, s.x1) for s in segs] == [(10, 69), (90, 139), (160, 229)]
    # rows 14..23 of the mask, counted from below the border (row 5): the middle is row 18
    assert {s.y for s in segs} == {100 + 18}
    assert segs[0].center == ((10 + 69) / 2, segs[0].y)
    assert shots.viewport_columns(mask(width, 60, boxes)) == (0, 300)          # left of the border
    assert shots.viewport_columns(mask(width, 60, boxes[:-1])) == (0, width)   # no side panel


def test_missing_programs_exit_3(shots, tiny_rrd, tmp_path, capsys):
    assert shots.main([str(tiny_rrd), "--out", str(tmp_path), "--chromium", str(tmp_path / "none")]) == 3
    assert "apt-get install" in capsys.readouterr().err
    # (with Chromium present or not, a missing rerun is reported the same way)
    if shots.find_chromium() is not None:
        assert shots.main([str(tiny_rrd), "--out", str(tmp_path), "--rerun", str(tmp_path / "none")]) == 3
        assert "rerun" in capsys.readouterr().err


def test_find_chromium_honours_the_environment(shots, tmp_path, monkeypatch):
    fake = tmp_path / "my-chrome"
    fake.write_text("#!/bin/sh\n")
    fake.chmod(0o755)
    monkeypatch.setenv("ATLS_CHROMIUM", str(fake))
    assert shots.find_chromium() == str(fake)
    assert shots.find_chromium(str(tmp_path / "absent")) is None     # --chromium wins over the environment
    monkeypatch.setenv("ATLS_CHROMIUM", str(tmp_path / "absent"))
    assert shots.find_chromium() is None


def test_bad_arguments(shots, tiny_rrd, tmp_path):
    with pytest.raises(SystemExit) as e:
        shots.main([str(tiny_rrd), "--viewport", "huge"])
    assert e.value.code == 2
    assert shots.main([str(tmp_path / "absent.rrd"), "--out", str(tmp_path)]) == 1


def test_tabs_asked_for(shots, tmp_path):
    titles = ["no_filter", "filter", "compare"]
    assert shots.wanted_tabs(None, titles, tmp_path) == [0, 1, 2]
    assert shots.wanted_tabs("compare, 1", titles, tmp_path) == [2, 0]
    assert shots.wanted_tabs(None, [], tmp_path) == [0]       # no tabs: one screenshot of the viewport
    with pytest.raises(shots.Failure, match="no tab 'x'"):
        shots.wanted_tabs("x", titles, tmp_path)


def test_scale_and_size_arguments(shots):
    args = shots.build_parser().parse_args(["a.rrd", "--scale", "0.5", "--viewport", "1200x800"])
    assert args.scale == 0.5 and args.viewport == (1200, 800)
    for bad in (["--scale", "0"], ["--scale", "2"], ["--scale", "half"]):
        with pytest.raises(SystemExit):
            shots.build_parser().parse_args(["a.rrd", *bad])


def test_every_option_says_its_default(shots):
    for action in shots.build_parser()._actions:
        if action.option_strings and action.dest not in ("help",):
            assert "default" in (action.help or ""), action.dest


def test_colours_reduced_to_a_palette(shots):
    """--colors: an 8-bit palette PNG, the same size, the few colours of a plot kept exactly."""
    pytest.importorskip("PIL")
    import io

    from PIL import Image

    img = Image.new("RGB", (64, 32), (255, 255, 255))
    for x in range(64):
        img.putpixel((x, 10), (31, 119, 180))       # a blue line
        img.putpixel((x, 20), (255, 127, 14))       # an orange one
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    small = Image.open(io.BytesIO(shots.reduce_colors(buf.getvalue(), 16)))
    assert small.mode == "P" and small.size == (64, 32)
    rgb = small.convert("RGB")
    assert rgb.getpixel((5, 10)) == (31, 119, 180) and rgb.getpixel((5, 20)) == (255, 127, 14)
    assert rgb.getpixel((5, 0)) == (255, 255, 255)


def ink_share(png: Path) -> float:
    """The share of pixels away from the picture's most common colour: near 0 for a blank page."""
    from PIL import Image

    with Image.open(png) as im:
        rgb = np.asarray(im.convert("RGB"), dtype=np.int16)
    colours, counts = np.unique(rgb.reshape(-1, 3), axis=0, return_counts=True)
    return float((np.abs(rgb - colours[counts.argmax()]).sum(axis=2) > 60).mean())


def test_pictures_rescaled(shots):
    """--scale: the picture's size times the factor, flat colours kept."""
    import io

    from PIL import Image

    img = Image.new("RGB", (200, 100), (255, 255, 255))
    img.paste((31, 119, 180), (0, 0, 100, 100))
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    with Image.open(io.BytesIO(shots.rescale(buf.getvalue(), 0.75))) as small:
        assert small.size == (150, 75)
        assert small.getpixel((20, 40)) == (31, 119, 180) and small.getpixel((130, 40)) == (255, 255, 255)


@pytest.mark.slow
def test_a_tab_of_a_recording_in_the_viewer(shots, tiny_rrd, tmp_path):
    """The whole tool on the system Chromium, for one tab (the viewer takes 20-30 s to load on 2
    cores; each further tab about 9 s): the viewer is drawn, not a blank or loading page, and the
    click selected the tab asked for (the viewer opens on the first tab)."""
    pytest.importorskip("playwright")
    if shots.find_chromium() is None:
        pytest.skip("Chromium is not installed (apt-get install -y chromium)")
    out = tmp_path / "shots"
    # Its own process, as it is used: Playwright's sync API refuses to start beside another running
    # instance in one thread, and pytest-playwright's session-wide one may be running in this worker.
    done = subprocess.run([sys.executable, str(SCRIPT), str(tiny_rrd), "--out", str(out), "--viewport", "800x480",
                           "--interval", "1", "--timeout", "120", "--tab-timeout", "30", "--panels", "show",
                           "--tabs", "compare", "-q"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.split() == [str(out / "tiny_03_compare.png")]
    files = sorted(out.glob("*.png"))
    assert [f.name for f in files] == ["tiny_03_compare.png"]
    from PIL import Image

    with Image.open(files[0]) as im:
        rgb = np.asarray(im.convert("RGB"), dtype=np.int16)
    assert rgb.shape == (480, 800, 3)
    assert ink_share(files[0]) > 0.01                      # the viewer's panels and plots are drawn
    band = rgb[shots.TAB_BAND[0]:shots.TAB_BAND[1]]
    highlight = np.nonzero((band[..., 2] > 180) & (band[..., 0] < 90))[1]   # the selected tab's blue
    # The tab bar's titles as ink (the highlight joins the selected title to its neighbour): the
    # highlight has left the first tab, where the viewer opens, for the last.
    segs = shots.find_tab_titles(shots.ink_rows(_png(band)))
    assert len(highlight) > 200 and len(segs) >= 2, (len(highlight), segs)
    assert segs[0].x1 < highlight.min() and highlight.max() <= segs[-1].x1 + 15, (highlight.min(), segs)


def _png(rgb: np.ndarray) -> bytes:
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgb.astype(np.uint8)).save(buf, format="PNG")
    return buf.getvalue()
