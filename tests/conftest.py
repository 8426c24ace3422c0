"""Shared test data and helpers."""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import pytest


@contextlib.contextmanager
def on_import_path(root: Path, module_prefix: str) -> Iterator[Path]:
    """``root`` on sys.path and PYTHONPATH (spawned workers import from it too) while the block runs;
    afterwards both are restored and the modules named ``module_prefix*`` are forgotten."""
    sys.path.insert(0, str(root))
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = str(root) + (os.pathsep + old if old else "")
    try:
        yield root
    finally:
        sys.path.remove(str(root))
        if old is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = old
        for mod in [m for m in sys.modules if m.startswith(module_prefix)]:
            del sys.modules[mod]


@contextlib.contextmanager
def plugin_module(root: Path, name: str, text: str) -> Iterator[Path]:
    """The module ``name`` of source ``text`` written under ``root`` and importable (by the spawned
    workers too: :func:`on_import_path`) while the block runs."""
    (root / f"{name}.py").write_text(text)
    with on_import_path(root, name):
        yield root


PLAIN_SCALER = '''
from atls.scalers import PathSample


class Plain:
    """x(t) = r(t): the nominal time-law."""

    name = "plain"

    def __init__(self, context, options):
        self.timelaw = context.timelaw

    def reset(self):
        pass

    def sample(self, k, t, q, qdot):
        x, xdot, xddot = self.timelaw.evaluate(t)
        return PathSample(x, xdot, xddot, x, xdot)
'''
"""The source of a plugin scaler that plays the nominal time-law, for test plugins to extend."""

# A two-hinge arm with gravity, off-axis centres of mass and damping, written
# inline so that the dynamics tests do not depend on a file in models/.
ARM_XML = """
<mujoco model="arm2">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="1e-4" integrator="RK4" gravity="0 0 -9.81"><flag contact="disable"/></option>
  <custom><numeric name="atls_velocity_limit" data="2.0 3.0"/></custom>
  <worldbody>
    <body name="l1" pos="0 0 0.5">
      <joint name="j1" type="hinge" axis="0 1 0" damping="0.05"/>
      <inertial pos="0.2 0 0.01" mass="2.0" diaginertia="0.01 0.03 0.025"/>
      <body name="l2" pos="0.4 0 0">
        <joint name="j2" type="hinge" axis="0 1 0" damping="0.02"/>
        <inertial pos="0.15 0.02 0" mass="1.2" diaginertia="0.004 0.011 0.009"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="m1" joint="j1" ctrlrange="-40 40"/>
    <motor name="m2" joint="j2" ctrlrange="-20 20"/>
  </actuator>
</mujoco>
"""


# --- pytest-playwright on the system Chromium ---------------------------------------------------

SYSTEM_CHROMIUM = shutil.which(os.environ.get("ATLS_CHROMIUM") or "chromium")
CHROMIUM_FLAGS = ["--disable-gpu", "--disable-background-networking", "--disable-quic", "--disable-sync"]


@pytest.fixture(scope="session")
def browser_type_launch_args(browser_type_launch_args):
    """pytest-playwright's launch arguments with the system Chromium: Playwright's own browser
    download (``playwright install``) is never needed; the tests that open a page skip without it."""
    if SYSTEM_CHROMIUM is None:
        pytest.skip("Chromium is not installed (apt-get install -y chromium, or set ATLS_CHROMIUM to its executable)")
    return {**browser_type_launch_args, "executable_path": SYSTEM_CHROMIUM, "args": CHROMIUM_FLAGS}


@dataclass
class PageWatch:
    """What a page reported: console errors, uncaught exceptions, failed loads; every URL it asked for."""

    errors: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)

    @property
    def external_requests(self) -> list[str]:
        """URLs outside ``file:``, ``data:``, ``blob:`` and ``about:``: a self-contained page has none."""
        return [u for u in self.requests if u.split(":", 1)[0] not in ("file", "data", "blob", "about")]


@pytest.fixture
def page_watch(page) -> PageWatch:
    """The :class:`PageWatch` of pytest-playwright's ``page``, listening from before its first ``goto``."""
    watch = PageWatch()
    page.on("console", lambda m: watch.errors.append(f"console: {m.text}") if m.type == "error" else None)
    page.on("pageerror", lambda e: watch.errors.append(f"uncaught: {e}"))
    page.on("requestfailed", lambda r: watch.errors.append(f"failed load: {r.url} ({r.failure})"))
    page.on("request", lambda r: watch.requests.append(r.url))
    return watch
