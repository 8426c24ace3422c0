"""Every example of the README runs: its files are written, its commands and Python run.

The README marks its examples with HTML comments (invisible on the rendered page):
``<!-- file: NAME -->`` before a block that is a file a user writes, ``<!-- run -->``
before shell commands, ``<!-- python -->`` before Python to run, ``<!-- show: PATH -->``
before an excerpt of a repository file (every line of it must be in that file).  They run
in an empty folder holding a copy of ``examples/``, as a user would run them.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"<!-- (file|run|python|show)(?::\s*(\S+))? -->\s*\n```[a-z]*\n(.*?)```", re.S)


def blocks() -> list[tuple[str, str | None, str]]:
    return [(kind, arg, body) for kind, arg, body in BLOCK.findall((REPO / "README.md").read_text())]


def test_the_readme_marks_its_examples():
    kinds = [k for k, _, _ in blocks()]
    assert kinds.count("file") >= 3 and kinds.count("run") >= 3 and kinds.count("python") >= 2


def test_excerpts_are_true_to_their_files():
    for kind, arg, body in blocks():
        if kind == "show":
            text = (REPO / arg).read_text()
            for line in body.strip().splitlines():
                assert line in text, (arg, line)


@pytest.mark.slow
def test_every_example_runs(tmp_path):
    shutil.copytree(REPO / "examples", tmp_path / "examples")
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
           "MPLBACKEND": "Agg"}
    for kind, arg, body in blocks():
        if kind == "file":
            (tmp_path / arg).parent.mkdir(parents=True, exist_ok=True)
            (tmp_path / arg).write_text(body)
    for kind, arg, body in blocks():
        if kind == "python":
            proc = subprocess.run([sys.executable, "-c", body], cwd=tmp_path, env=env, capture_output=True,
                                  text=True, timeout=600)
            assert proc.returncode == 0, body + proc.stdout + proc.stderr
        elif kind == "run":
            for line in body.strip().splitlines():
                proc = subprocess.run(["bash", "-c", line], cwd=tmp_path, env=env, capture_output=True, text=True,
                                      timeout=600)
                assert proc.returncode == 0, line + "\n" + proc.stdout + proc.stderr
    plugin = tomllib.loads((tmp_path / "my_plugin" / "pyproject.toml").read_text())
    module, _, attr = plugin["project"]["entry-points"]["atls.scalers"]["slowdown"].partition(":")
    assert (tmp_path / f"{module}.py").exists() and f"class {attr}" in (tmp_path / f"{module}.py").read_text()
