"""Every example of the README and of the documentation pages (docs/**/*.md) runs.

The pages mark their examples with HTML comments (invisible on the rendered page), on the line
before the block: ``<!-- file: NAME -->`` a file a user writes, ``<!-- run -->`` shell commands
(one per line), ``<!-- python -->`` Python to run, ``<!-- show: PATH -->`` an excerpt of a
repository file (every line of it must be in that file), ``<!-- no-run: REASON -->`` a block
that cannot run here (it makes a virtual environment, opens a window, takes minutes), with the
reason and where it does run.  The rule: every fenced block with a language tag is marked; a
block without a tag is a usage line, an output or a diagram, never code to run.  The examples
run in one empty folder holding a copy of ``examples/`` and ``experiments/``, as a user of a
checkout would run them: the README's first, then the pages' in alphabetical order.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FENCE = re.compile(r"^```(\S*)\s*$")
MARK = re.compile(r"^<!-- (file|run|python|show|no-run)(?::\s*(.*?))? -->$")
SET_UP = ("python3 -m venv .venv && . .venv/bin/activate && pip install -e . && atls run",
          "python3 -m venv .venv && . .venv/bin/activate && pip install -e '.[test,ray]' && pytest")
# figures that change with every speed-up: they belong on docs/performance.md only
TIMING = re.compile(r"\d\s*(?:runs/min|M steps/s|us a cycle|min \d+ s\b)|half a minute|about a minute")


@dataclass(frozen=True)
class Block:
    page: str
    line: int              # the line of the opening fence, 1-based
    lang: str              # the fence's language tag, "" for none
    kind: str | None       # the marker's kind, None where unmarked
    arg: str | None        # the marker's argument: a file name, a path or a reason
    body: str

    def where(self) -> str:
        return f"{self.page}:{self.line}"


def pages() -> list[Path]:
    return [REPO / "README.md", *sorted((REPO / "docs").glob("**/*.md"))]


def parse(page: Path) -> list[Block]:
    """The fenced blocks of one page, each with the marker on the last non-blank line before it."""
    lines, found, i = page.read_text().splitlines(), [], 0
    name = str(page.relative_to(REPO))
    while i < len(lines):
        opening = FENCE.match(lines[i])
        if not opening:
            i += 1
            continue
        end = next((j for j in range(i + 1, len(lines)) if lines[j].rstrip() == "```"), None)
        assert end is not None, f"{name}:{i + 1}: a fence that never closes"
        before = next((lines[j].strip() for j in range(i - 1, -1, -1) if lines[j].strip()), "")
        mark = MARK.match(before)
        found.append(Block(name, i + 1, opening.group(1), mark and mark.group(1), mark and mark.group(2),
                           "\n".join(lines[i + 1:end]) + "\n"))
        i = end + 1
    return found


def blocks() -> list[Block]:
    return [b for page in pages() for b in parse(page)]


def test_every_code_block_is_marked():
    for b in blocks():
        if b.lang:
            assert b.kind, f"{b.where()}: a ```{b.lang} block without a marker (file, run, python, show or no-run)"
        else:
            assert not b.kind, f"{b.where()}: a marked block needs its language tag"
        if b.kind == "no-run":
            assert b.arg and len(b.arg.split()) >= 3, f"{b.where()}: no-run needs its reason"
        if b.kind in ("file", "show"):
            assert b.arg, f"{b.where()}: {b.kind} needs its path"
        if b.kind == "python":
            assert b.lang == "python", b.where()
        if b.kind == "run":
            assert b.lang == "bash", b.where()


def test_the_pages_mark_their_examples():
    kinds = [b.kind for b in blocks()]
    assert kinds.count("file") >= 3 and kinds.count("run") >= 4 and kinds.count("python") >= 3
    assert len(pages()) >= 11  # the README and the site's ten pages
    names = [b.arg for b in blocks() if b.kind == "file"]
    assert len(names) == len(set(names)), f"two pages write the same file: {names}"


def test_excerpts_are_true_to_their_files():
    for b in blocks():
        if b.kind == "show":
            text = (REPO / b.arg).read_text()
            for line in b.body.strip().splitlines():
                assert line in text, (b.where(), b.arg, line)


def test_the_readme_is_a_front_page():
    readme = (REPO / "README.md").read_text()
    assert len(readme.splitlines()) <= 200
    for command in SET_UP:  # CI and new users run these verbatim
        assert f"```bash\n{command}\n```" in readme, command
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", readme)
    local = [link for link in links if "://" not in link]
    assert local and all((REPO / link).exists() for link in local), [l for l in local if not (REPO / l).exists()]
    # the paper's table is on the site's home page too: the same rows, never two versions
    rows = [line for line in readme.splitlines() if line.startswith("| ")]
    home = (REPO / "docs" / "index.md").read_text().splitlines()
    assert rows and all(row in home for row in rows)


def test_timings_live_on_the_performance_page():
    for page in pages():
        if page.name == "performance.md":
            continue
        for number, line in enumerate(page.read_text().splitlines(), 1):
            assert not TIMING.search(line), f"{page.relative_to(REPO)}:{number}: a timing outside docs/performance.md"


@pytest.mark.slow
def test_every_example_runs(tmp_path):
    for folder in ("examples", "experiments"):
        shutil.copytree(REPO / folder, tmp_path / folder)
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
           "MPLBACKEND": "Agg"}
    for b in blocks():
        if b.kind == "file":
            (tmp_path / b.arg).parent.mkdir(parents=True, exist_ok=True)
            (tmp_path / b.arg).write_text(b.body)
    for b in blocks():
        if b.kind == "python":
            proc = subprocess.run([sys.executable, "-c", b.body], cwd=tmp_path, env=env, capture_output=True,
                                  text=True, timeout=600)
            assert proc.returncode == 0, b.where() + "\n" + b.body + proc.stdout + proc.stderr
        elif b.kind == "run":
            for line in b.body.strip().splitlines():
                proc = subprocess.run(["bash", "-c", line], cwd=tmp_path, env=env, capture_output=True, text=True,
                                      timeout=600)
                assert proc.returncode == 0, b.where() + ": " + line + "\n" + proc.stdout + proc.stderr
    plugin = tomllib.loads((tmp_path / "my_plugin" / "pyproject.toml").read_text())
    module, _, attr = plugin["project"]["entry-points"]["atls.scalers"]["slowdown"].partition(":")
    assert (tmp_path / f"{module}.py").exists() and f"class {attr}" in (tmp_path / f"{module}.py").read_text()
