"""The scripts in examples/ run as a user runs them, from an empty folder, and say what they promise."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
PROMISES = {
    "own_scaler.py": ["uniform_slowdown", "atls completes in"],
    "own_robot_urdf.py": ["consistency", "e_max"],
    "sweep_analysis.py": ["e_max [m] against the true q", "failed runs: 0"],
    "from_objects.py": ["planar_2r_objects: 3 runs", "filter_margin", "completes in"],
    "core_only.py": ["reached the end of the path after", "simulators and plotting loaded: none"],
}


def test_every_example_is_checked():
    assert sorted(p.name for p in EXAMPLES.glob("*.py")) == sorted(PROMISES)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(PROMISES))
def test_example_runs(name, tmp_path):
    proc = subprocess.run([sys.executable, str(EXAMPLES / name)], capture_output=True, text=True, cwd=tmp_path,
                          timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for text in PROMISES[name]:
        assert text in proc.stdout, (text, proc.stdout)
