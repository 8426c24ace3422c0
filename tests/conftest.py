"""Shared test data and helpers."""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path
from typing import Iterator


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
