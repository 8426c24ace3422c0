"""Adversarial harness (issue 19, "Faults a user meets"): every fault a user can cause, as a case with
the outcome that must follow.

Each case drives the real ``atls`` command (or the Python API, or the config parser) into one fault:
a full disk (a real tmpfs mount), a resumed sweep whose settings changed, a scaler plugin that
raises, returns nonsense or kills its process (``benchmarks/adversary_plugins/adv_scalers.py``),
two writers into one folder, a killed sweep, a script without ``if __name__ == "__main__":``,
bad API arguments, values that make no sense, models that cannot be simulated, and bad values of
every config key.  The config keys come from the config's own schema: the harness wraps
``atls.experiment.config._Reader.get`` while it parses every experiment, sweep and suite in ``experiments/``,
records each full key and its kind, and generates bad values by kind, so that keys added later are
covered without a change here.

Each case states its expected outcome (exit status, words in stderr, files present or absent, rows
in the table), runs under a timeout, and gets one verdict: ``pass``, ``traceback`` (a Python
traceback in the output, or an exception that is not an ``AtlsError``), ``silent acceptance``
(exit 0 without the expected error or warning), ``lost or mixed rows``, ``hang`` (past its
timeout), ``other mismatch``, or ``skipped`` (the machine cannot stage the fault, e.g. no tmpfs
mount without root).  The harness prints the table of cases and the counts, and exits 1 when any
case failed.  At most two cases run at once (the machine has 2 cores); every subprocess runs with
its address space capped (``MEMORY_CAP``) so that a case that allocates without bound cannot take
the machine's memory from other work.

    python benchmarks/adversary.py [--subset ci] [--only PATTERN] [--json FILE] [--jobs 2] [--list]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import fnmatch
import json
import math
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from machine import load_average  # benchmarks/machine.py, beside this script

REPO = Path(__file__).resolve().parents[1]
EXPERIMENTS = REPO / "experiments"
PLUGINS = Path(__file__).resolve().parent / "adversary_plugins"
PLANAR_TEXT = (EXPERIMENTS / "planar_2r_spline.toml").read_text()
MEMORY_CAP = 6 << 30
"""Address-space limit of every subprocess (bytes): the sweeps and runs here need under 2 GiB."""
TRACEBACK = "Traceback (most recent call last)"
WARNING = "atls: warning:"

PASS, TRACE, SILENT, ROWS, HANG, MISMATCH, SKIPPED = (
    "pass", "traceback", "silent acceptance", "lost or mixed rows", "hang", "other mismatch", "skipped")
FAILURES = (TRACE, SILENT, ROWS, HANG, MISMATCH)


# --- cases and outcomes ----------------------------------------------------------------------


@dataclass(frozen=True)
class Outcome:
    """What a case found: its verdict and a short account of what happened."""

    verdict: str
    got: str


@dataclass(frozen=True)
class Case:
    """One fault: ``check(folder)`` stages it in an empty folder and judges what happened."""

    id: str
    defect: str
    what: str
    expected: str
    check: Callable[[Path], Outcome]
    ci: bool = False


@dataclass(frozen=True)
class Result:
    case: Case
    outcome: Outcome
    wall_s: float

    def as_dict(self) -> dict[str, Any]:
        c = self.case
        return {"id": c.id, "defect": c.defect, "what": c.what, "expected": c.expected,
                "got": self.outcome.got, "verdict": self.outcome.verdict, "wall_s": round(self.wall_s, 2)}


@dataclass
class Proc:
    """A finished (or timed-out) process: exit status, output, and whether it ran past its limit."""

    rc: int | None
    out: str
    err: str
    hung: bool = False

    @property
    def text(self) -> str:
        return self.out + self.err

    def brief(self) -> str:
        if self.hung:
            return "no exit before the timeout"
        last = [ln for ln in self.err.splitlines() if ln.strip() and "%|" not in ln]
        return f"exit {self.rc}" + (f": {shorten(last[-1])}" if last else "")


def shorten(text: str, n: int = 110) -> str:
    text = " ".join(text.split())
    return text if len(text) <= n else text[: n - 3] + "..."


# --- processes ----------------------------------------------------------------------------------


def child_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of the command: the misbehaving plugins on PYTHONPATH (spawned workers
    inherit it), no colour, no progress terminal tricks."""
    env = dict(os.environ)
    old = env.get("PYTHONPATH")
    env["PYTHONPATH"] = str(PLUGINS) + (os.pathsep + old if old else "")
    env.update(extra or {})
    return env


def _cap_memory() -> None:
    os.setsid()  # its own process group: a timeout kills its workers too
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP, MEMORY_CAP))


def start(argv: Sequence[str], cwd: Path, stdin: str | None = None,
          env: dict[str, str] | None = None) -> subprocess.Popen:
    return subprocess.Popen(list(argv), cwd=cwd, env=child_env(env), text=True, preexec_fn=_cap_memory,
                            stdin=subprocess.PIPE if stdin is not None else subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def kill_group(p: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(p.pid, signal.SIGKILL)


def finish(p: subprocess.Popen, timeout: float, stdin: str | None = None) -> Proc:
    """Wait for ``p``; past ``timeout`` kill its whole group and call it hung."""
    try:
        out, err = p.communicate(stdin, timeout=timeout)
        kill_group(p)  # workers it left behind
        return Proc(p.returncode, out, err)
    except subprocess.TimeoutExpired:
        kill_group(p)
        out, err = p.communicate()
        return Proc(p.returncode, out, err, hung=True)


def atls(args: Sequence[str], cwd: Path, timeout: float = 60.0) -> Proc:
    return finish(start([sys.executable, "-m", "atls.cli", *map(str, args)], cwd), timeout)


def python(script: str, cwd: Path, timeout: float = 60.0, stdin: bool = False) -> Proc:
    """``script`` as a file run by Python, or fed to ``python -`` on stdin."""
    if stdin:
        return finish(start([sys.executable, "-"], cwd, stdin=script), timeout, stdin=script)
    (cwd / "script.py").write_text(script)
    return finish(start([sys.executable, "script.py"], cwd), timeout)


# --- judging ------------------------------------------------------------------------------------


def warnings_of(p: Proc) -> list[str]:
    return [ln for ln in p.err.splitlines() if ln.startswith(WARNING)]


def judge(p: Proc, rc: int | Iterable[int], words: Sequence[str] = (), any_words: Sequence[str] = (),
          where: str = "err") -> Outcome:
    """The usual verdict: a hang, a traceback, the exit status (exit 0 where an error was expected is
    a silent acceptance), then the words (all of ``words``, one of ``any_words``) in the output."""
    codes = {rc} if isinstance(rc, int) else set(rc)
    if p.hung:
        return Outcome(HANG, p.brief())
    if TRACEBACK in p.text:
        return Outcome(TRACE, p.brief())
    if p.rc not in codes:
        return Outcome(SILENT if p.rc == 0 else MISMATCH, p.brief())
    text = p.err if where == "err" else p.text
    missing = [w for w in words if w.lower() not in text.lower()]
    if any_words and not any(w.lower() in text.lower() for w in any_words):
        missing.append(" or ".join(any_words))
    if missing:
        return Outcome(SILENT if p.rc == 0 else MISMATCH, f"{p.brief()} [missing: {'; '.join(missing)}]")
    return Outcome(PASS, p.brief())


def error_or_warning(p: Proc, key: str, also: Sequence[str] = (), avoid: str | None = None) -> Outcome:
    """Exit 2 naming ``key``, or exit 0 with an ``atls: warning:`` line naming it (and ``also``, and
    not matching the regular expression ``avoid``); never a silent exit 0."""
    if p.hung:
        return Outcome(HANG, p.brief())
    if TRACEBACK in p.text:
        return Outcome(TRACE, p.brief())
    if p.rc == 2:
        return judge(p, 2, [key])
    lines = [w for w in warnings_of(p) if key.lower() in w.lower() and all(a.lower() in w.lower() for a in also)]
    if p.rc in (0, 3) and lines:
        if avoid and any(re.search(avoid, w, re.I) for w in lines):
            return Outcome(MISMATCH, f"exit {p.rc}; the warning says what it must not: {shorten(lines[0])}")
        return Outcome(PASS, f"exit {p.rc}; {shorten(lines[0])}")
    said = warnings_of(p)
    extra = f"; other warnings: {shorten(said[0])}" if said else "; no warning"
    return Outcome(SILENT if p.rc == 0 else MISMATCH, p.brief() + extra)


def leftovers(folder: Path) -> list[str]:
    """Staging folders and temporary files anywhere under ``folder`` (a half-written output)."""
    if not folder.exists():
        return []
    return sorted(str(q.relative_to(folder)) for q in folder.rglob("*")
                  if q.name.startswith(".atls-staging") or q.name.endswith(".tmp"))


def read_rows(table: Path) -> list[dict] | None:
    """The rows of a runs.parquet, read back with pyarrow (``None`` when there is no readable table)."""
    import pyarrow.parquet as pq

    try:
        return pq.read_table(table).to_pylist()
    except (OSError, ValueError, Exception):  # noqa: BLE001 (any unreadable table is no table)
        return None


def summary_rows(file: Path) -> list[dict] | None:
    try:
        return json.loads(file.read_text())["runs"]
    except (OSError, ValueError, KeyError):
        return None


# --- configs ------------------------------------------------------------------------------------

RUN_NONE = """
[[run]]
name = "no_filter"
scaler = "none"
"""

RUNS_NONE_ATLS = RUN_NONE + """
[[run]]
name = "filter"
scaler = "atls"
"""

RUN_NOISY = """
[[run]]
name = "filter_noise"
scaler = "atls"
noise = { kind = "uniform", q_pp = 2e-3, qdot_pp = 2e-2, seed = 1 }
"""

SWEEP_TINY = """
[sweep]
run = "filter_noise"
seeds = 3
scaler = ["none", "atls"]
"""


def planar(folder: Path, duration: float = 0.3, runs: str = RUNS_NONE_ATLS, extra: str = "",
           name: str = "adv", edit: Callable[[str], str] = lambda t: t) -> Path:
    """The 2R arm's spline experiment, ``duration`` seconds, with ``runs`` (``[[run]]`` tables) and
    ``extra`` (a ``[sweep]``, a ``[plant]``) instead of its own runs."""
    head = PLANAR_TEXT.split("[[run]]")[0]
    head = head.replace("duration = 3.0", f"duration = {duration}").replace(
        'name = "planar_2r_spline"', f'name = "{name}"')
    p = folder / f"{name}.toml"
    p.write_text(edit(head) + runs + extra)
    return p


def plugin_run(scaler: str) -> str:
    return RUN_NONE + f'\n[[run]]\nname = "plugin"\nscaler = "{scaler}"\n'


def suite(folder: Path, experiments: Sequence[str], scalers: Sequence[str], seeds: int = 1,
          overrides: str = "", name: str = "advsuite") -> Path:
    p = folder / f"{name}.toml"
    p.write_text(f'[suite]\nname = "{name}"\nexperiments = {json.dumps(list(experiments))}\n'
                 f"scalers = {json.dumps(list(scalers))}\nseeds = {seeds}\n{overrides}")
    return p


def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML for {v!r}")


def toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def to_toml(doc: dict[str, Any]) -> str:
    """A document as TOML: top-level values first (``run = [ {...}, ... ]``), then one table each."""
    top = [f"{toml_key(k)} = {toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    tables = [f"[{toml_key(k)}]\n" + "".join(f"{toml_key(kk)} = {toml_value(vv)}\n" for kk, vv in v.items())
              for k, v in doc.items() if isinstance(v, dict)]
    return "\n".join(top) + "\n\n" + "\n".join(tables)


ARM_URDF = """<?xml version="1.0"?>
<robot name="adv2">
  <link name="base"/>
  <link name="l1">
    <inertial><origin xyz="0.2 0 0"/><mass value="2.0"/>
      <inertia ixx="0.002" iyy="0.03" izz="0.03" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="l2">
    <inertial><origin xyz="0.15 0 0"/><mass value="{mass2}"/>
      <inertia ixx="{inertia2}" iyy="{inertia2}" izz="{inertia2}" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/><origin xyz="0 0 0.5"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="{effort1}" velocity="3"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/><origin xyz="0.4 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="{effort2}" velocity="3"/>
  </joint>
{extra}
</robot>
"""

EXTRA_LINK = """  <link name="{link}">
    <inertial><origin xyz="0.05 0 0"/><mass value="0.3"/>
      <inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="{joint}" type="revolute">
    <parent link="{parent}"/><child link="{link}"/><origin xyz="0.1 0 0"/><axis xyz="0 1 0"/>
    <limit lower="{lower}" upper="{upper}" effort="10" velocity="3"/>{mimic}
  </joint>
"""

URDF_CONFIG = """
[experiment]
name = "adv_urdf"
duration = 0.3

[robot]
model = "adv2.urdf"
{robot}

[controller]
kp = {kp}
kv = {kv}

[path]
kind = "joint_spline"
waypoints = {waypoints}
x_end = 1.0
bc = "clamped"

[timelaw]
kind = "trapezoidal"
end = 1.0
velocity = 2.0
accel = 10.0
""" + RUNS_NONE_ATLS


def urdf_arm(folder: Path, mass2: float = 1.0, effort1: float = 60.0, effort2: float = 30.0,
             extra: Sequence[dict] = (), robot: str = "", dof: int = 2) -> Path:
    """A 2-link URDF arm in a vertical plane (and ``extra`` links, each a dict of EXTRA_LINK's
    fields) and a short joint-spline experiment on its first ``dof`` joints."""
    links = "".join(EXTRA_LINK.format(**{"lower": -3, "upper": 3, "mimic": "", **x}) for x in extra)
    inertia = 0.01 if mass2 > 0 else 0.0
    (folder / "adv2.urdf").write_text(ARM_URDF.format(mass2=mass2, inertia2=inertia, effort1=effort1,
                                                      effort2=effort2, extra=links))
    wp = [[0.1 * (i + 1) * (1 + j % 2) for j in range(dof)] for i in range(3)]
    p = folder / "adv_urdf.toml"
    p.write_text(URDF_CONFIG.format(robot=robot, kp=[100.0] * dof, kv=[20.0] * dof, waypoints=wp))
    return p


@contextlib.contextmanager
def full_disk(folder: Path, size: str = "200k", leave: int | None = None):
    """A real tmpfs of ``size`` mounted at ``folder/disk`` (filled until ``leave`` bytes are free when
    given); yields ``None`` where the machine cannot mount one (not root)."""
    mnt = folder / "disk"
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        yield None
        return
    try:
        if leave is not None:
            st = os.statvfs(mnt)
            with contextlib.suppress(OSError), open(mnt / "filler", "wb") as f:
                f.write(b"\0" * max(0, st.f_bavail * st.f_frsize - leave))
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


NO_MOUNT = Outcome(SKIPPED, "cannot mount a tmpfs here (needs root)")


# --- defect 1: a full disk ------------------------------------------------------------------------


def disk_case(argv: Callable[[Path, Path], list[str]], size: str = "200k", leave: int | None = None,
              timeout: float = 45.0) -> Callable[[Path], Outcome]:
    """Run ``argv(folder, mount)`` onto a full tmpfs: exit 4, the message names a file on the mount,
    no staging folder or temporary file left there, never a hang."""

    def check(folder: Path) -> Outcome:
        with full_disk(folder, size, leave) as mnt:
            if mnt is None:
                return NO_MOUNT
            p = atls(argv(folder, mnt), folder, timeout)
            o = judge(p, 4, [str(mnt)])
            left = leftovers(mnt)
            if o.verdict == PASS and left:
                return Outcome(MISMATCH, f"{p.brief()}; left: {', '.join(left[:3])}")
            return o

    return check


def defect1() -> list[Case]:
    exp4 = "exit 4 within 45 s; the message names the file on the mount; no staging folder left"
    return [
        Case("disk-run", "1", "atls run onto a 200k tmpfs, --no-figures", exp4,
             disk_case(lambda f, m: ["run", planar(f), "--out", m, "--no-figures"]), ci=True),
        Case("disk-run-figures", "1", "atls run with figures (no recording) onto a 200k tmpfs", exp4,
             disk_case(lambda f, m: ["run", planar(f), "--out", m, "--no-recording"])),
        Case("disk-run-all", "1", "atls run with figures and recording onto a 200k tmpfs", exp4,
             disk_case(lambda f, m: ["run", planar(f), "--out", m])),
        Case("disk-compare", "1", "atls compare onto a 200k tmpfs", exp4,
             disk_case(lambda f, m: ["compare", planar(f), "--scalers", "none,atls", "--out", m])),
        Case("disk-compare-figure", "1", "atls compare, no recording, onto a tmpfs with 20 kB free", exp4,
             disk_case(lambda f, m: ["compare", planar(f), "--scalers", "none,atls", "--out", m,
                                     "--no-recording"], leave=20_000)),
        Case("disk-sweep", "1", "a sweep's table onto a full tmpfs", exp4,
             disk_case(lambda f, m: ["sweep", planar(f, runs=RUN_NOISY, extra=SWEEP_TINY), "--out", m,
                                     "--workers", "1", "--no-progress"], leave=0), ci=True),
        Case("disk-bench", "1", "atls bench onto a full tmpfs", exp4,
             disk_case(lambda f, m: ["bench", suite(f, [str(planar(f, runs=RUN_NOISY))], ["none"]), "--out", m,
                                     "--workers", "1", "--no-progress", "--no-recording"], leave=0)),
    ]


# --- defect 2: --resume with changed settings -------------------------------------------------------

COMPARED = ("e_max", "e_max_measured", "q_pp", "qdot_pp", "options", "status")


def sweep_argv(cfg: Path, out: str, *more: str) -> list[str]:
    return ["sweep", cfg, "--out", out, "--workers", "1", "--no-progress", *more]


def by_id(rows: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for r in rows:
        out.setdefault(r["run_id"], []).append(r)
    return out


def same_rows(got: list[dict], want: list[dict]) -> str | None:
    """Why the table ``got`` is not the table ``want`` of a fresh sweep (one row per run, the same
    figures); ``None`` when they agree."""
    g, w = by_id(got), by_id(want)
    dup = [k for k, v in g.items() if len(v) > 1]
    if dup:
        return f"{len(dup)} runs have several rows"
    if set(g) != set(w):
        return f"runs {len(set(w) - set(g))} missing, {len(set(g) - set(w))} extra"
    for k in w:
        a, b = g[k][0], w[k][0]
        diff = [c for c in COMPARED if a.get(c) != b.get(c)]
        if diff:
            return f"row {k.split('|')[0]} {a['scaler']} differs from a fresh sweep in {', '.join(diff)}"
    return None


def resume_case(change: Callable[[str], str], refuse_only: bool = False, grow: bool = False) -> Callable[[Path], Outcome]:
    """A sweep of 6 runs with ``--limit 2``, then ``change`` to its config, then ``--resume``:
    refused (exit 2), or (unless ``refuse_only``) exit 0 with the table a fresh sweep of the changed
    config writes; with ``grow`` (an extended grid) it must resume, keeping the first rows."""

    def check(folder: Path) -> Outcome:
        cfg = planar(folder, runs=RUN_NOISY, extra=SWEEP_TINY)
        first = atls(sweep_argv(cfg, "out", "--limit", "2"), folder, 60)
        if first.rc != 0:
            return Outcome(MISMATCH, f"the first sweep: {first.brief()}")
        table = folder / "out" / "adv" / "runs.parquet"
        before = read_rows(table) or []
        cfg.write_text(change(cfg.read_text()))
        p = atls(sweep_argv(cfg, "out", "--resume"), folder, 60)
        if p.hung or TRACEBACK in p.text:
            return judge(p, 0)
        if p.rc == 2 and not grow:
            return Outcome(PASS, p.brief())
        if p.rc != 0 or refuse_only:
            return Outcome(SILENT if p.rc == 0 else MISMATCH, p.brief())
        ref = atls(sweep_argv(cfg, "fresh", "--force"), folder, 60)
        got, want = read_rows(table), read_rows(folder / "fresh" / "adv" / "runs.parquet")
        if ref.rc != 0 or want is None:
            return Outcome(MISMATCH, f"the fresh sweep: {ref.brief()}")
        why = same_rows(got or [], want)
        if why:
            return Outcome(ROWS, f"exit 0; {why}")
        if grow:
            kept = {r["run_id"]: r["wall_s"] for r in got}
            rerun = [r for r in before if kept.get(r["run_id"]) != r["wall_s"]]
            if rerun:
                return Outcome(MISMATCH, f"exit 0 but {len(rerun)} finished runs were run again")
        return Outcome(PASS, f"exit 0; {len(got)} rows as a fresh sweep")

    return check


def defect2() -> list[Case]:
    either = "exit 2 (refused), or exit 0 with every row of the new settings (as a fresh sweep)"
    return [
        Case("resume-options", "2", "--resume after adding options.atls = { torque_margin = 0.3 } to [sweep]", either,
             resume_case(lambda t: t.replace('scaler = ["none", "atls"]',
                                             'scaler = ["none", "atls"]\noptions.atls = { torque_margin = 0.3 }')),
             ci=True),
        Case("resume-noise", "2", "--resume after changing [sweep] noise", either,
             resume_case(lambda t: t.replace('scaler = ["none", "atls"]', 'scaler = ["none", "atls"]\n'
                                             'noise = { kind = "uniform", q_pp = 8e-3, qdot_pp = 2e-2, seed = 1 }'))),
        Case("resume-more-seeds", "2", "--resume after extending the grid (seeds 3 -> 5)",
             "exit 0; only the new runs run; the table as a fresh sweep",
             resume_case(lambda t: t.replace("seeds = 3", "seeds = 5"), grow=True)),
        Case("resume-kp", "2", "--resume after changing controller.kp", "exit 2 (refused)",
             resume_case(lambda t: t.replace("kp = [400.0, 100.0]", "kp = [300.0, 100.0]"), refuse_only=True)),
    ]


# --- defect 3 and the misbehaving plugins ------------------------------------------------------------

BEHAVIOURS: dict[str, tuple[str, Sequence[str]]] = {
    # name: (plugin reference, words of which one must say why the run failed)
    "raise": ("adv_scalers:RaiseInSample", ("adversary-sample-boom",)),
    "wrong-type": ("adv_scalers:WrongType", ("PathSample", "type", "str")),
    "wrong-length": ("adv_scalers:WrongLength", ("PathSample", "length", "field", "values", "tuple")),
    "nan": ("adv_scalers:NaNSample", ("finite", "nan")),
    "reset-raises": ("adv_scalers:ResetRaises", ("adversary-reset-boom",)),
    "init-raises": ("adv_scalers:InitRaises", ("adversary-init-boom",)),
    "sysexit": ("adv_scalers:SysExitInSample", ("SystemExit", "exit")),
    "os-exit": ("adv_scalers:OsExitInSample", ("worker", "died", "exit", "killed", "terminated", "crash")),
}
OS_EXIT_STATUS = 57  # adv_scalers.OS_EXIT_STATUS


def failed_rows(rows: list[dict], scaler: str, words: Sequence[str]) -> str | None:
    """Why ``rows`` are not: every row of ``scaler`` failed saying one of ``words``, every other ok."""
    bad = [r for r in rows if r.get("scaler") == scaler]
    good = [r for r in rows if r.get("scaler") != scaler]
    if not bad:
        return f"no row of {scaler}"
    for r in bad:
        err = str(r.get("error") or "")
        if r.get("status", "failed") == "ok" or not err:
            return f"a row of {scaler} is not marked failed"
        if not any(w.lower() in err.lower() for w in words):
            return f"its error does not say why: {shorten(err, 70)}"
    if not good or any(r.get("error") or r.get("status", "ok") != "ok" for r in good):
        return "the other runs are not all fine"
    return None


def plugin_in_run(behaviour: str, compare: bool = False) -> Callable[[Path], Outcome]:
    ref, words = BEHAVIOURS[behaviour]

    def check(folder: Path) -> Outcome:
        if compare:
            p = atls(["compare", planar(folder), "--scalers", f"none,{ref}", "--out", "out", "--no-figures",
                      "--no-recording"], folder, 60)
            summary = folder / "out" / "adv" / "compare" / "summary.json"
        else:
            p = atls(["run", planar(folder, runs=plugin_run(ref)), "--out", "out", "--no-figures",
                      "--no-recording"], folder, 60)
            summary = folder / "out" / "adv" / "summary.json"
        if behaviour == "os-exit":
            o = judge(p, OS_EXIT_STATUS)
            left = leftovers(folder / "out")
            return Outcome(MISMATCH, f"{p.brief()}; left: {left[0]}") if o.verdict == PASS and left else o
        allowed = {2, 3} if behaviour == "init-raises" else {3}  # a scaler that cannot be built may be refused
        o = judge(p, allowed)
        if o.verdict != PASS:
            return o
        if p.rc == 2:
            return judge(p, 2, ["plugin"], any_words=words)
        rows = summary_rows(summary)
        why = "no summary.json" if rows is None else failed_rows(rows, ref, words)
        return Outcome(MISMATCH, f"exit 3 but {why}") if why else Outcome(PASS, "exit 3; the failed row says why")

    return check


def plugin_in_table(behaviour: str, bench: bool = False) -> Callable[[Path], Outcome]:
    ref, words = BEHAVIOURS[behaviour]

    def check(folder: Path) -> Outcome:
        cfg = planar(folder, runs=RUN_NOISY, extra=SWEEP_TINY.replace("seeds = 3", "seeds = 2").replace(
            '"none", "atls"', f'"none", "{ref}"'))
        if bench:
            p = atls(["bench", suite(folder, [str(cfg)], ["none", ref], seeds=2), "--out", "out", "--workers", "2",
                      "--no-progress", "--no-recording"], folder, 90)
            table = folder / "out" / "advsuite" / "runs.parquet"
        else:
            p = atls(sweep_argv(cfg, "out", "--workers", "2"), folder, 90)
            table = folder / "out" / "adv" / "runs.parquet"
        allowed = {2, 3} if behaviour == "init-raises" else {3}
        o = judge(p, allowed)
        if o.verdict != PASS or p.rc == 2:
            return judge(p, 2, ["plugin"], any_words=words) if p.rc == 2 else o
        rows = read_rows(table)
        why = "no readable runs.parquet" if rows is None else failed_rows(rows, ref, words)
        if why:
            return Outcome(ROWS if rows is None or "not all fine" in why else MISMATCH, f"exit 3 but {why}")
        return Outcome(PASS, f"exit 3; {len(rows)} rows, the plugin's failed saying why")

    return check


def fine_in(command: str, ref: str, words: Sequence[str] = (), slow: bool = False) -> Callable[[Path], Outcome]:
    """A scaler that is odd but works (slow; unpicklable): the command finishes with exit 0 (with a
    warning that names ``words`` where given)."""

    def check(folder: Path) -> Outcome:
        duration = 0.05 if slow else 0.3
        if command in ("run", "compare"):
            cfg = planar(folder, duration=duration, runs=plugin_run(ref))
            argv = (["run", cfg] if command == "run" else ["compare", cfg, "--scalers", f"none,{ref}"])
            p = atls([*argv, "--out", "out", "--no-figures", "--no-recording"], folder, 60)
            if slow:
                return error_or_warning(p, "real", also=["time"])
            return judge(p, 0)
        cfg = planar(folder, duration=duration, runs=RUN_NOISY, extra=SWEEP_TINY.replace("seeds = 3", "seeds = 1")
                     .replace('"none", "atls"', f'"none", "{ref}"'))
        argv = (["bench", suite(folder, [str(cfg)], ["none", ref]), "--no-recording"] if command == "bench"
                else ["sweep", cfg])
        p = atls([*argv, "--out", "out", "--workers", "2", "--no-progress"], folder, 90)
        if not slow:
            return judge(p, 0)
        if p.rc == 0 and not any(re.search(words[0], w, re.I) for w in warnings_of(p)):  # kept in its row
            name = "advsuite" if command == "bench" else "adv"
            rows = read_rows(folder / "out" / name / "runs.parquet") or []
            said = [str(r.get("warnings")) for r in rows if r.get("scaler") == ref and r.get("warnings")]
            if said and all(re.search(words[0], s, re.I) for s in said):
                return Outcome(PASS, f"exit 0; the row's warning: {shorten(said[0], 60)}")
        return error_or_warning(p, "real", also=["time"])

    return check


def defect3() -> list[Case]:
    cases = []
    for b in BEHAVIOURS:
        if b == "os-exit":
            exp_run = f"exit {OS_EXIT_STATUS} (the plugin's own); nothing half-written left"
        elif b == "init-raises":
            exp_run = "exit 2 naming the run and why, or exit 3 with the failed row saying why; others written"
        else:
            exp_run = "exit 3; the plugin's row failed saying why; the other run's row ok"
        exp_table = "exit 3; only the plugin's rows failed, saying why; the other rows ok"
        ci = b in ("raise", "os-exit")
        cases += [
            Case(f"plugin-{b}-run", "3", f"atls run with a scaler: {b}", exp_run, plugin_in_run(b), ci=ci),
            Case(f"plugin-{b}-compare", "3", f"atls compare with a scaler: {b}", exp_run,
                 plugin_in_run(b, compare=True), ci=b == "nan"),
            Case(f"plugin-{b}-sweep", "3", f"atls sweep with a scaler: {b}", exp_table, plugin_in_table(b),
                 ),  # a killed worker costs the pool a restart: too slow for the CI subset
            Case(f"plugin-{b}-bench", "3", f"atls bench with a scaler: {b}", exp_table,
                 plugin_in_table(b, bench=True)),
        ]
    slow_exp = "a warning that it cannot run in real time (or in the row's warnings); no hang"
    for cmd in ("run", "compare", "sweep", "bench"):
        cases.append(Case(f"plugin-slow-{cmd}", "plugins", f"atls {cmd}: a scaler taking 50 ms of a 1 ms cycle",
                          slow_exp, fine_in(cmd, "adv_scalers:Slow", [r"real[ -]time"], slow=True)))
    for cmd in ("sweep", "bench"):
        for ref in ("adv_scalers:Unpicklable", "adv_scalers:unpicklable_factory"):
            cases.append(Case(f"plugin-unpicklable-{cmd}-{ref.split(':')[1]}", "plugins",
                              f"atls {cmd}: an unpicklable scaler ({ref.split(':')[1]})",
                              "exit 0, every row ok (workers get names, not objects)", fine_in(cmd, ref)))
    return cases


# --- defect 4: two writers into one folder -------------------------------------------------------------


def concurrent_case(argv: Callable[[Path], list[str]]) -> Callable[[Path], Outcome]:
    def check(folder: Path) -> Outcome:
        args = [sys.executable, "-m", "atls.cli", *map(str, argv(folder))]
        procs = [start(args, folder), start(args, folder)]
        done = [finish(p, 90) for p in procs]
        for d in done:
            if d.hung or TRACEBACK in d.text:
                return judge(d, 0)
        codes = sorted(d.rc for d in done)
        got = f"exits {codes[0]} and {codes[1]}"
        return Outcome(PASS, got) if codes == [0, 1] else Outcome(ROWS if codes == [0, 0] else MISMATCH, got)

    return check


def defect4() -> list[Case]:
    return [
        Case("concurrent-run", "4", "two atls run of one experiment into one --out at once",
             "exactly one exits 1 (the other 0)",
             concurrent_case(lambda f: ["run", planar(f), "--out", "out", "--no-figures"]), ci=True),
        Case("concurrent-sweep", "4", "two sweeps into one --out at once", "exactly one exits 1 (the other 0)",
             concurrent_case(lambda f: sweep_argv(planar(f, runs=RUN_NOISY, extra=SWEEP_TINY), "out"))),
    ]


# --- defect 5: a killed sweep keeps its rows -------------------------------------------------------------


def killed_sweep(folder: Path) -> Outcome:
    """SIGKILL a sweep of 200 short runs 3 s after its fifth run finished; every run that finished
    more than 2 s before the kill must be a row of runs.parquet.  When each run finished is what its
    scaler (``adv_scalers:FinishMarker``) writes at its last control sample."""
    marker = "adv_scalers:FinishMarker"
    log = folder / "finished.log"
    cfg = planar(folder, duration=0.5, runs=RUN_NOISY.replace('scaler = "atls"', f'scaler = "{marker}"'),
                 extra=SWEEP_TINY.replace("seeds = 3", "seeds = 200").replace('["none", "atls"]', f'["{marker}"]'))
    p = start([sys.executable, "-m", "atls.cli", "sweep", str(cfg), "--out", "out", "--workers", "1", "--no-progress"],
              folder, env={"ADV_FINISH_LOG": str(log), "ADV_END": "0.5"})

    def finished() -> list[float]:
        return [float(x) for x in log.read_text().split()] if log.exists() else []

    t0 = time.monotonic()
    while time.monotonic() - t0 < 60 and len(finished()) < 5 and p.poll() is None:
        time.sleep(0.05)
    time.sleep(3.0)
    if p.poll() is not None:
        return Outcome(MISMATCH, f"the sweep ended (exit {p.returncode}) before the kill")
    killed = time.time()
    p.send_signal(signal.SIGKILL)
    p.wait()
    time.sleep(0.5)
    kill_group(p)
    done = sum(t < killed - 2.0 for t in finished())
    rows = read_rows(folder / "out" / "adv" / "runs.parquet")
    have = len(rows) if rows is not None else 0
    got = f"{done} runs finished 2 s before the kill, {have if rows is not None else 'no readable'} rows in the table"
    if done == 0:
        return Outcome(MISMATCH, "no run finished 2 s before the kill")
    return Outcome(PASS if have >= done else ROWS, got)


# --- defect 6: a script without the main guard -------------------------------------------------------------

SCRIPT = """
import sys
from atls import api
from atls.core.errors import AtlsError
try:
    {call}
except AtlsError as exc:
    print("ATLS-ERROR:", exc)
    sys.exit(2)
rows = {rows}
failed = [r for r in rows if r.get("status") != "ok"]
print("ROWS", len(rows), "FAILED", len(failed))
"""


def script_case(kind: str, stdin: bool) -> Callable[[Path], Outcome]:
    def check(folder: Path) -> Outcome:
        cfg = planar(folder, runs=RUN_NOISY, extra=SWEEP_TINY.replace("seeds = 3", "seeds = 2"))
        if kind == "sweep":
            call = f"res = api.sweep({str(cfg)!r}, out='out', workers=2, progress=False)"
            rows = "res.rows"
            table = folder / "out" / "adv" / "runs.parquet"
        else:
            s = suite(folder, [str(cfg)], ["none", "atls"], seeds=2)
            call = f"res = api.bench({str(s)!r}, out='out', workers=2, recording=False)"
            table = folder / "out" / "advsuite" / "runs.parquet"
            rows = f"__import__('pyarrow.parquet').parquet.read_table({str(table)!r}).to_pylist()"
        p = python(SCRIPT.format(call=call, rows=rows), folder, 120, stdin=stdin)
        if p.hung or TRACEBACK in p.text:
            return judge(p, 0)
        m = re.search(r"ROWS (\d+) FAILED (\d+)", p.out)
        if p.rc == 0 and m:
            n, failed = int(m.group(1)), int(m.group(2))
            if n and not failed:
                return Outcome(PASS, f"ran in process: {n} rows, none failed")
            return Outcome(SILENT, f"normal return with {failed} of {n} runs failed")
        err = re.search(r"ATLS-ERROR: (.*)", p.out)
        if p.rc == 2 and err and "__main__" in err.group(1):
            if table.exists():
                return Outcome(MISMATCH, "the atls error came after runs were written")
            return Outcome(PASS, f"atls error: {shorten(err.group(1), 80)}")
        return Outcome(MISMATCH, p.brief() + (f"; {shorten(err.group(1), 70)}" if err else ""))

    return check


def defect6() -> list[Case]:
    exp = "runs correctly in process, or one atls error before any run saying to add the main guard"
    return [
        Case("script-sweep", "6", "api.sweep from a script without the main guard", exp, script_case("sweep", False),
             ci=True),
        Case("script-sweep-stdin", "6", "api.sweep from a script on stdin", exp, script_case("sweep", True)),
        Case("script-bench", "6", "api.bench from a script without the main guard", exp, script_case("bench", False)),
        Case("script-bench-stdin", "6", "api.bench from a script on stdin", exp, script_case("bench", True)),
    ]


# --- defect 7: the API's errors ---------------------------------------------------------------------------

API_SCRIPT = """
import json
from atls import api
from atls.core.errors import AtlsError
CFG = {cfg!r}
p = api.prepare(api.load(CFG))
try:
    r = {expr}
    names = [row.get("scaler") for row in r.rows()] if hasattr(r, "rows") and callable(r.rows) else None
    print("OUTCOME", json.dumps({{"outcome": "returned", "type": type(r).__name__, "scalers": names}}))
except AtlsError as exc:
    print("OUTCOME", json.dumps({{"outcome": "atls", "type": type(exc).__name__, "message": str(exc)}}))
except BaseException as exc:
    print("OUTCOME", json.dumps({{"outcome": "other", "type": type(exc).__name__, "message": str(exc)}}))
"""


def api_case(expr: str, names: Sequence[str], returns: list[str] | None = None) -> Callable[[Path], Outcome]:
    """``expr`` (with ``p`` a prepared tiny experiment, ``CFG`` its file) raises an AtlsError naming
    one of ``names``; or, with ``returns``, returns a comparison of exactly those scalers."""

    def check(folder: Path) -> Outcome:
        cfg = planar(folder, runs=RUN_NOISY, extra=SWEEP_TINY)
        p = python(API_SCRIPT.format(cfg=str(cfg), expr=expr), folder, 60)
        m = re.search(r"OUTCOME (.*)", p.out)
        if p.hung or not m:
            return judge(p, 0) if p.hung or TRACEBACK in p.text else Outcome(MISMATCH, p.brief())
        r = json.loads(m.group(1))
        if returns is not None:
            ok = r["outcome"] == "returned" and r["scalers"] == returns
            return Outcome(PASS if ok else MISMATCH, f"{r['outcome']} {r['type']}: "
                           + (str(r.get("scalers")) if r["outcome"] == "returned" else shorten(r["message"], 80)))
        got = f"{r['type']}: {shorten(r.get('message', ''), 80)}" if r["outcome"] != "returned" else \
            f"returned a {r['type']}"
        if r["outcome"] == "returned":
            return Outcome(SILENT, got)
        if r["outcome"] == "other":
            return Outcome(TRACE, got)
        if not any(n in r["message"] for n in names):
            return Outcome(MISMATCH, got + f" [names none of {', '.join(names)}]")
        return Outcome(PASS, got)

    return check


def defect7() -> list[Case]:
    exp = "an AtlsError whose message names {}"
    specs = [
        ("api-run-nosuch", 'api.run(p, "nosuch")', ["nosuch"], True),
        ("api-run-5", "api.run(p, 5)", ["5", "spec"], False),
        ("api-compare-nosuch", 'api.compare(p, ["nosuch"])', ["nosuch"], False),
        ("api-override-run-scaler", 'api.load(CFG, {"run.scaler": "atls"})', ["run.scaler"], False),
        ("api-load-none", "api.load(None)", ["None", "source"], False),
        ("api-load-42", "api.load(42)", ["42", "source"], False),
        ("api-compare-empty", "api.compare(p, [])", ["scalers", "[]"], False),
        ("api-sweep-seeds-0", "api.sweep(CFG, seeds=0, out='out', progress=False)", ["seeds"], True),
    ]
    cases = [Case(i, "7", expr, exp.format(" or ".join(repr(n) for n in names)), api_case(expr, names), ci=ci)
             for i, expr, names, ci in specs]
    cases.append(Case("api-compare-string", "7", 'api.compare(p, "atls")', "a comparison of the one scaler 'atls'",
                      api_case('api.compare(p, "atls")', [], returns=["atls"]), ci=True))
    return cases


# --- defect 8: silent nonsense ---------------------------------------------------------------------------


def nonsense(make: Callable[[Path], list[str]], key: str, also: Sequence[str] = (), avoid: str | None = None,
             timeout: float = 30.0) -> Callable[[Path], Outcome]:
    def check(folder: Path) -> Outcome:
        return error_or_warning(atls(make(folder), folder, timeout), key, also, avoid)

    return check


def run_argv(cfg: Path) -> list[str]:
    return ["run", cfg, "--out", "out", "--no-figures", "--no-recording"]


def defect8() -> list[Case]:
    exp = "exit 2 naming {0}, or one line 'atls: warning:' naming {0}; never a silent exit 0"
    plant = "\n[plant]\ntimestep = 1e-9\n"
    cases = [
        ("nonsense-duration", "experiment.duration = 1e-6", "duration",
         lambda f: run_argv(planar(f, duration=1e-6)), {}, True),
        ("nonsense-timestep", "plant.timestep = 1e-9", "timestep",
         lambda f: run_argv(planar(f, runs=RUNS_NONE_ATLS + plant)), {}, True),
        ("nonsense-q_pp", "noise q_pp = 1e300", "q_pp",
         lambda f: run_argv(planar(f, runs=RUN_NOISY.replace("q_pp = 2e-3", "q_pp = 1e300"))), {}, False),
        ("nonsense-mass_scale", "mass_scale = 1e300", "mass_scale",
         lambda f: run_argv(planar(f, runs=RUNS_NONE_ATLS + "mass_scale = 1e300\n")), {}, False),
        ("nonsense-sweep-seeds", "sweep.seeds = 10**7", "seeds",
         lambda f: sweep_argv(planar(f, runs=RUN_NOISY, extra=SWEEP_TINY.replace("seeds = 3", "seeds = 10000000")),
                              "out"), {}, False),
        ("nonsense-kv_scale", "a sweep's kv_scale = 1e6 (a gain warning)", "kv",
         lambda f: sweep_argv(planar(f, runs=RUN_NOISY, extra=SWEEP_TINY.replace("seeds = 3", "seeds = 1")
                                     + "kv_scale = 1e6\n"), "out"), {}, False),
        ("nonsense-kv-tiny", "kv = [1e-12, 1e-12] (the gain warning must not advise lowering kv)", "kv",
         lambda f: run_argv(planar(f, edit=lambda t: t.replace("kv = [80.0, 20.0]", "kv = [1e-12, 1e-12]"))),
         {"avoid": r"lower[^.;]*\bkv\b|lower controller\.kv"}, False),
        ("nonsense-slow-scaler", "a scaler whose sample() takes 50 ms of a 1 ms cycle (real time)", "real",
         lambda f: run_argv(planar(f, duration=0.05, runs=plugin_run("adv_scalers:Slow"))), {"also": ["time"]},
         False),
        ("nonsense-incomplete", "a duration shorter than the completion (did not complete)", "duration",
         lambda f: run_argv(planar(f, duration=0.3)), {"also": ["complete"]}, True),
        ("nonsense-suite-seeds", "a suite's seeds where no experiment has a noisy run", "seeds",
         lambda f: ["bench", suite(f, [str(planar(f))], ["none"], seeds=3), "--out", "out", "--workers", "1",
                    "--no-progress", "--no-recording"], {}, False),
    ]
    return [Case(i, "8", what, exp.format(key), nonsense(make, key, **kw), ci=ci) for i, what, key, make, kw, ci in cases]


# --- defect 9: error messages ---------------------------------------------------------------------------


def urdf_case(make: Callable[[Path], Path], rc: int | set, words: Sequence[str] = (), absent: Sequence[str] = (),
              one_line: Sequence[str] = (), at_most_once: str | None = None) -> Callable[[Path], Outcome]:
    def check(folder: Path) -> Outcome:
        p = atls(run_argv(make(folder)), folder, 60)
        o = judge(p, rc, words)
        if o.verdict != PASS:
            return o
        errors = [ln for ln in p.err.splitlines() if ln.startswith("atls: error:")]
        bad = [a for a in absent if any(a in e for e in errors)]
        if bad:
            return Outcome(MISMATCH, f"{p.brief()} [names {', '.join(bad)}]")
        if one_line and not any(all(w in e for w in one_line) for e in errors):
            return Outcome(MISMATCH, f"{p.brief()} [not all of {', '.join(one_line)} in one message]")
        if at_most_once and p.text.count(at_most_once) > 1:
            return Outcome(MISMATCH, f"{p.brief()} [{at_most_once!r} printed {p.text.count(at_most_once)} times]")
        return o

    return check


def zero_mass_mjcf(folder: Path) -> Path:
    xml = (REPO / "models" / "planar_2r.xml").read_text()
    xml = re.sub(r'<inertial pos="0.4 0 0" mass="2.5" diaginertia="[^"]*"/>',
                 '<inertial pos="0.4 0 0" mass="0" diaginertia="0 0 0"/>', xml)
    (folder / "zero.xml").write_text(xml)
    return planar(folder, edit=lambda t: t.replace('model = "planar_2r"', 'model = "zero.xml"'))


def defect9() -> list[Case]:
    mjminval = "mass and inertia of moving bodies must be larger than mjMINVAL"
    mimic = [dict(link="l3", joint="mimic_a", parent="l2", mimic='\n    <mimic joint="j1" multiplier="1"/>'),
             dict(link="l4", joint="mimic_b", parent="l3", mimic='\n    <mimic joint="j2" multiplier="0.5"/>'),
             dict(link="l5", joint="mimic_fixed", parent="l4", mimic='\n    <mimic joint="j1" multiplier="2"/>')]
    equal = [dict(link="l3", joint="frozen", parent="l2", lower=0, upper=0)]
    return [
        Case("urdf-baseline", "9", "the harness's URDF arm itself", "exit 0 (the fixture is sound)",
             urdf_case(lambda f: urdf_arm(f), 0)),
        Case("urdf-zero-mass", "9", "a zero-mass URDF link", f"exit 2; the message holds MuJoCo's '{mjminval}'",
             urdf_case(lambda f: urdf_arm(f, mass2=0.0), 2, [mjminval]), ci=True),
        Case("mjcf-zero-mass", "9", "a zero-mass MJCF body", f"exit 2; the message holds MuJoCo's '{mjminval}'",
             urdf_case(zero_mass_mjcf, 2, [mjminval])),
        Case("urdf-mimic", "9", "URDF mimic joints (one declared fixed)",
             "exit 2; one message lists mimic_a and mimic_b, not mimic_fixed",
             urdf_case(lambda f: urdf_arm(f, extra=mimic, dof=4, robot='fixed_joints = ["mimic_fixed"]'), 2,
                       ["mimic"], absent=["'mimic_fixed' mimics"], one_line=["mimic_a", "mimic_b"])),
        Case("urdf-effort-list", "9", "robot.effort given as a list", "exit 2 naming robot.effort, with the table form",
             nonsense(lambda f: run_argv(urdf_arm(f, effort2=0, robot="effort = [30.0]")), "robot.effort",
                      also=()), ci=False),
        Case("urdf-effort-list-hint", "9", "robot.effort given as a list: the hint",
             "exit 2; the message shows the table form { j2 = ... }",
             urdf_case(lambda f: urdf_arm(f, effort2=0, robot="effort = [30.0]"), 2, ["robot.effort"],
                       one_line=["{", "="])),
        Case("urdf-weak", "9", "a URDF arm that cannot hold itself", "exit 2 naming effort, not robot.tau_max",
             urdf_case(lambda f: urdf_arm(f, effort1=0.01, effort2=0.01), 2, ["effort"], absent=["robot.tau_max"])),
        Case("urdf-equal-limits", "9", "a URDF joint with equal lower and upper limits (fixed)",
             "exit 0; Pinocchio's equal-limits warning at most once",
             urdf_case(lambda f: urdf_arm(f, extra=equal, robot='fixed_joints = ["frozen"]'), 0,
                       at_most_once="has equal lower and upper limits")),
    ]


# --- bad values of every config key --------------------------------------------------------------------------


@dataclass(frozen=True)
class KeySpec:
    """One config key as the parser reads it: the full key, its kind (a ``_Reader`` kind, ``param``
    for a path or time-law parameter, or a sweep or suite kind), its constraints, and a shipped
    config where it was read (the base the bad values go into)."""

    key: str
    kind: str
    file: str
    positive: bool = False
    default: Any = None
    lower: float | None = None
    lower_ok: bool = True


def generalised(key: str) -> str:
    return re.sub(r"\[\d+\]", "[*]", key)


def discover_schema() -> list[KeySpec]:
    """Every key the parsers read while they parse every config in ``experiments/`` (``_Reader.get``
    and ``_Reader.done`` wrapped in this process), the sweep grid's keys (``atls.sweep.grid.KEYS``,
    ranges from ``atls.sweep.parameters``) and the suite's (``atls.bench.suite.SUITE_KEYS``)."""
    from atls.experiment import config as cf
    from atls.bench import suite as st
    from atls.sweep import grid, parameters

    found: dict[str, KeySpec] = {}
    current = {"file": ""}
    get, done = cf._Reader.get, cf._Reader.done

    def recording_get(self, k, kind, default=..., *, positive=False):
        full = self.key(k)
        found.setdefault(generalised(full), KeySpec(full, kind, current["file"], positive,
                                                    None if default is ... else default))
        return get(self, k, kind, default, positive=positive)

    def recording_done(self):  # keys read without get(): path and time-law parameters, fixed_joints
        for k in self.used:
            full = self.key(k)
            if generalised(full) not in found and k in self.table:
                v = self.table[k]
                kind = "table" if isinstance(v, dict) else "param"
                found[generalised(full)] = KeySpec(full, kind, current["file"], default=v)
        return done(self)

    cf._Reader.get, cf._Reader.done = recording_get, recording_done
    try:
        files = sorted(EXPERIMENTS.glob("*.toml"), key=lambda f: ("suite" in cf.read_toml(f), f.name))
        for f in files:  # the suites last: the keys of the experiments they load belong to those files
            current["file"] = str(f)
            doc = cf.read_toml(f)
            if "suite" in doc:
                st.parse_suite(f, doc)
                continue
            e = cf.parse_experiment(f, doc)
            if "sweep" in doc:
                grid.parse_sweep(e)
    finally:
        cf._Reader.get, cf._Reader.done = get, done
    sweep_file = next(str(f) for f in sorted(EXPERIMENTS.glob("*.toml")) if "sweep" in cf.read_toml(f))
    for k in grid.KEYS:
        p = parameters.BY_NAME.get(k)
        found[f"sweep.{k}"] = KeySpec(f"sweep.{k}", "factor" if p else k, sweep_file,
                                      lower=p.lower if p else None, lower_ok=p.lower_ok if p else True)
    for k in ("run", "options", "also"):
        found.setdefault(f"sweep.{k}", KeySpec(f"sweep.{k}", f"sweep-{k}", sweep_file))
    suite_file = str(EXPERIMENTS / "quick.toml")
    for k in st.SUITE_KEYS:
        found[f"suite.{k}"] = KeySpec(f"suite.{k}", f"suite-{k}", suite_file)
    return list(found.values())


NAN, INF = float("nan"), float("inf")
INTERFACE_PER_JOINT = ("robot.qddot_max", "robot.qdddot_max", "robot.tau_rate_max")
"""The interface limits: a number for every joint or one per joint (``"none"`` drops the model's)."""


def lookup(doc: dict, key: str) -> Any:
    node: Any = doc
    for name, index in re.findall(r"([^.\[\]]+)|\[(\d+)\]", key):
        try:
            node = node[int(index)] if index else node[name]
        except (KeyError, IndexError, TypeError):
            return None
    return node


def bad_values(spec: KeySpec, current: Any) -> list[tuple[str, Any]]:
    """(label, value) pairs that no sane config holds for this key, by its kind."""
    k = spec.kind
    if spec.key in INTERFACE_PER_JOINT:  # a number (every joint), a list of one per joint, or "none"
        n = len(current) if isinstance(current, list) else 2
        return [("empty", []), ("string", "x"), ("bool", True), ("nan", NAN), ("zero", 0.0), ("negative", -1.0),
                ("huge", 1e300), ("nan entry", [NAN] * n), ("huge entry", [1e300] * n), ("zero entry", [0.0] * n),
                ("wrong length", [1.0] * (n + 1))]
    if spec.key == "robot.tool_speed_max":
        return [("list", [1.0]), ("string", "x"), ("zero", 0.0), ("negative", -1.0), ("nan", NAN), ("huge", 1e300)]
    if k == "str":
        return [("int", 5), ("list", ["a"]), ("bool", True)] + ([("empty", "")] if spec.default != "" else [])
    if k == "bool":
        return [("string", "yes"), ("int", 1)]
    if k == "int":
        return [("float", 1.5), ("string", "1"), ("bool", True), ("negative", -1)]
    if k == "table":
        return [("string", "x"), ("int", 5), ("list", [1])]
    if k in ("float", "factor"):
        out = [("string", "1.0"), ("bool", True), ("nan", NAN), ("inf", INF), ("huge", 1e300), ("-inf", -INF)]
        if k == "float":
            out.append(("list", [1.0]))
            if spec.positive:
                out += [("negative", -1.0), ("zero", 0.0)]
        else:
            out += [("empty list", []), ("twice", [1.0, 1.0]), ("negative", -1.0)]
            if spec.lower is not None and not spec.lower_ok:
                out.append(("at the lower bound", spec.lower))
        return out
    if k == "vector":
        n = len(current) if isinstance(current, list) else 2
        out = [("empty", []), ("scalar", 1.0), ("string", "x"), ("nan entry", [NAN] * n), ("inf entry", [INF] * n),
               ("huge", [1e300] * n), ("wrong length", [1.0] * (n + 1))]
        if spec.positive:
            out += [("negative", [-1.0] * n), ("zero", [0.0] * n)]
        return out
    if k == "param":
        v = current if current is not None else spec.default
        if isinstance(v, bool):
            return [("string", "yes")]
        if isinstance(v, (int, float)):
            return [("string", "1.0"), ("nan", NAN), ("inf", INF), ("huge", 1e300), ("list", [1.0])]
        if isinstance(v, str):
            return [("int", 5), ("list", ["a"])]
        if isinstance(v, list) and v and all(isinstance(x, list) for x in v):
            n = len(v[0])
            return [("empty", []), ("nan entry", [[NAN] * n for _ in v]), ("huge", [[1e300] * n for _ in v]),
                    ("ragged", [[1.0] * n, [1.0] * (n + 1)] + v[2:]), ("string", "x")]
        if isinstance(v, list) and all(isinstance(x, str) for x in v):
            return [("string", "x"), ("empty name", [""]), ("int", 5)]
        if isinstance(v, list):
            n = len(v)
            return [("empty", []), ("nan entry", [NAN] * n), ("huge", [1e300] * n), ("wrong length", [1.0] * (n + 1)),
                    ("string", "x")]
        return [("string", "x")]
    table = {
        "seeds": [("zero", 0), ("negative", -1), ("empty", []), ("twice", [1, 1]), ("float", 1.5), ("string", "x")],
        "scaler": [("unknown", "nosuch"), ("empty", []), ("int", 5), ("twice", ["none", "none"])],
        "sweep-run": [("unknown", "nosuch"), ("int", 5)],
        "sweep-options": [("string", "x"), ("unknown scaler", {"nosuch": {}}), ("unknown option", {"atls": {"nosuch": 1}}),
                          ("bad option", {"atls": {"torque_margin": NAN}})],
        "sweep-also": [("string", "x"), ("unknown key", [{"nosuch": 1}])],
        "suite-name": [("int", 5), ("empty", ""), ("bad name", "a b/c")],
        "suite-description": [("int", 5)],
        "suite-experiments": [("empty", []), ("unknown", ["nosuch"]), ("int", 5), ("twice", ["quick_a", "quick_a"])],
        "suite-scalers": [("empty", []), ("unknown", ["nosuch"]), ("twice", ["none", "none"]), ("int", 5)],
        "suite-seeds": [("zero", 0), ("negative", -1), ("empty", []), ("float", 1.5), ("twice", [1, 1])],
        "suite-overrides": [("int", 5), ("unknown key", {"experiment.nosuch": 1}), ("bad value",
                                                                                   {"experiment.duration": -1.0})],
    }
    vals = table.get(k, [("int", 5), ("string", "x")])
    if k == "suite-experiments":  # the same experiment twice
        vals = [v if v[0] != "twice" else ("twice", ["planar_2r_spline", "planar_2r_spline"]) for v in vals]
    return vals


def set_key(doc: dict, key: str, value: Any) -> None:
    steps = re.findall(r"([^.\[\]]+)|\[(\d+)\]", key)
    node: Any = doc
    for i, (name, index) in enumerate(steps):
        last = i == len(steps) - 1
        step: Any = int(index) if index else name
        if last:
            node[step] = value
        else:
            if isinstance(step, str) and not isinstance(node.get(step), (dict, list)):
                node[step] = {}
            node = node[step]


@dataclass(frozen=True)
class KeyProbe:
    """One bad value of one key, with the key its error must name."""

    id: str
    key: str
    label: str
    file: str
    value: Any
    names: str
    section: str  # experiment, sweep or suite


def key_probes(specs: Sequence[KeySpec]) -> list[KeyProbe]:
    import tomllib

    probes, tables = [], set()
    for s in specs:
        doc = tomllib.loads(Path(s.file).read_text())
        section = "suite" if s.key.startswith("suite.") else "sweep" if s.key.startswith("sweep.") else "experiment"
        for label, value in bad_values(s, lookup(doc, s.key)):
            probes.append(KeyProbe(f"key-{s.key}-{label.replace(' ', '_')}", s.key, label, s.file, value, s.key,
                                   section))
        parent = s.key.rsplit(".", 1)[0] if "." in s.key else ""
        if parent and generalised(parent) not in tables:
            tables.add(generalised(parent))
            bogus = f"{parent}.adversary_unknown"
            probes.append(KeyProbe(f"key-{bogus}", bogus, "unknown key", s.file, 1, bogus, section))
    return probes


def _alarm(signum, frame):
    raise TimeoutError("the parser did not return within its time")


def names_key(pr: KeyProbe, exc: Exception) -> bool:
    """Whether the error names the probed key: the full key in its message, or the error located at
    the key's table (or a sibling key) with the key's own name as a word of the message
    (``path: invalid 'ellipse': center, cos and sin ...``); a suite's override, by the suite file and
    the dotted key it sets."""
    msg = str(exc)
    if pr.names in msg:
        return True
    parent, _, last = pr.names.rpartition(".")
    where = getattr(exc, "key", "") or ""
    if parent and (where == parent or where.rpartition(".")[0] == parent) and re.search(rf"\b{re.escape(last)}\b",
                                                                                       getattr(exc, "message", msg)):
        return True
    if pr.names == "suite.overrides" and isinstance(pr.value, dict):
        return Path(pr.file).name in msg and all(k in msg for k in pr.value)
    return False


def evaluate_probe(pr: KeyProbe) -> tuple[str, str]:
    """In the key worker: apply the bad value to the shipped config's document and parse it (and,
    when that accepts it, prepare the experiment); the verdict and what happened."""
    import copy
    import tomllib
    import warnings

    from atls.bench.suite import parse_suite
    from atls.experiment.config import parse_experiment
    from atls.core.errors import AtlsError
    from atls.experiment.prepare import prepare
    from atls.sweep.grid import parse_sweep

    doc = copy.deepcopy(tomllib.loads(Path(pr.file).read_text()))
    set_key(doc, pr.key, pr.value)
    signal.setitimer(signal.ITIMER_REAL, 20.0)
    try:
        with warnings.catch_warnings(record=True) as said:
            warnings.simplefilter("always")
            if pr.section == "suite":
                parse_suite(Path(pr.file), doc)
            else:
                e = parse_experiment(Path(pr.file), doc)
                if pr.section == "sweep":
                    parse_sweep(e)
                else:
                    prepare(e, build_scalers=False)
    except TimeoutError as exc:
        return HANG, str(exc)
    except AtlsError as exc:
        msg = str(exc)
        return (PASS if names_key(pr, exc) else MISMATCH), f"{type(exc).__name__}: {shorten(msg, 90)}"
    except BaseException as exc:  # noqa: BLE001 (anything but an AtlsError is a bug)
        return TRACE, f"{type(exc).__name__}: {shorten(str(exc), 90)}"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
    named = [str(w.message) for w in said if pr.names in str(w.message)]
    if named:
        return PASS, f"accepted with a warning: {shorten(named[0], 80)}"
    return SILENT, f"accepted {pr.value!r}"


def key_worker(file: Path) -> None:
    """``--key-worker FILE``: evaluate the probes in FILE (JSON) and write their verdicts beside it."""
    signal.signal(signal.SIGALRM, _alarm)
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP, MEMORY_CAP))
    probes = [KeyProbe(**d) for d in json.loads(file.read_text())]
    out = {}
    for pr in probes:
        out[pr.id] = evaluate_probe(pr)
        file.with_suffix(".out").write_text(json.dumps(out))


def key_batch(probes: Sequence[KeyProbe], timeout: float = 600.0) -> Callable[[Path], dict[str, Outcome]]:
    """All probes in one child process (the parser is cheap; a process per probe is not)."""

    def run(folder: Path) -> dict[str, Outcome]:
        f = folder / "probes.json"
        f.write_text(json.dumps([dataclasses.asdict(p) for p in probes]))
        p = finish(start([sys.executable, str(Path(__file__).resolve()), "--key-worker", str(f)], folder), timeout)
        res = json.loads(f.with_suffix(".out").read_text()) if f.with_suffix(".out").exists() else {}
        out = {k: Outcome(*v) for k, v in res.items()}
        for pr in probes:
            if pr.id not in out:
                out[pr.id] = Outcome(HANG if p.hung else TRACE, f"the key worker died: {p.brief()}")
        return out

    return run


def key_cli_case(pr: KeyProbe) -> Callable[[Path], Outcome]:
    """The same probe through the command: the config written as TOML, then ``atls run`` (or
    ``sweep``, ``bench``): exit 2 naming the key."""
    import tomllib

    def check(folder: Path) -> Outcome:
        doc = tomllib.loads(Path(pr.file).read_text())
        set_key(doc, pr.key, pr.value)
        cfg = folder / Path(pr.file).name
        cfg.write_text(to_toml(doc))
        cmd = {"experiment": run_argv(cfg), "sweep": sweep_argv(cfg, "out", "--limit", "1"),
               "suite": ["bench", cfg, "--out", "out", "--no-progress", "--no-recording"]}[pr.section]
        return judge(atls(cmd, folder, 60), 2, [pr.names])

    return check


CLI_SAMPLE = ("experiment.duration-nan", "controller.kp-wrong_length", "run[*].mass_scale-negative",
              "path.waypoints-nan_entry", "sweep.noise_scale-negative", "suite.seeds-zero", "robot.model-int",
              "timelaw.velocity-huge")
CLI_SAMPLE_CI = ("controller.kp-wrong_length", "sweep.noise_scale-negative")


def key_cases(ci: bool) -> tuple[list[KeyProbe], list[Case]]:
    probes = key_probes(discover_schema())
    sample = CLI_SAMPLE_CI if ci else CLI_SAMPLE
    cli = []
    for pr in probes:
        tag = f"{generalised(pr.key)}-{pr.label.replace(' ', '_')}"
        if tag in sample:
            cli.append(Case(f"cli-{pr.id}", "keys", f"atls with {pr.key} = {pr.value!r} ({pr.label})",
                            f"exit 2 naming {pr.key}", key_cli_case(pr), ci=True))
    return probes, cli


# --- running ------------------------------------------------------------------------------------------


def all_cases() -> list[Case]:
    return [*defect1(), *defect2(), *defect3(), *defect4(),
            Case("killed-sweep", "5", "SIGKILL a sweep 3 s after its fifth run finished",
                 "every row finished > 2 s before the kill is in runs.parquet", killed_sweep, ci=True),
            *defect6(), *defect7(), *defect8(), *defect9()]


def run_case(case: Case, root: Path) -> Result:
    folder = Path(tempfile.mkdtemp(prefix=f"{case.id[:40]}-", dir=root))
    t0 = time.monotonic()
    try:
        outcome = case.check(folder)
    except Exception as exc:  # noqa: BLE001 (a harness error is the case's failure, not the run's end)
        outcome = Outcome(MISMATCH, f"harness error: {type(exc).__name__}: {shorten(str(exc), 80)}")
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return Result(case, outcome, time.monotonic() - t0)


def select(cases: list[Case], subset: str | None, only: str | None) -> list[Case]:
    if subset == "ci":
        cases = [c for c in cases if c.ci]
    if only:
        cases = [c for c in cases if fnmatch.fnmatch(c.id, only) or only in c.id]
    return cases


def run_all(subset: str | None = None, only: str | None = None, jobs: int = 2,
            stream=sys.stdout) -> list[Result]:
    """Run the selected cases (the key probes in one child, the others two at a time); their results
    in the order of the table."""
    probes, cli = key_cases(subset == "ci")
    if only:
        probes = [p for p in probes if fnmatch.fnmatch(p.id, only) or only in p.id]
    cases = select(all_cases() + cli, subset, only)
    probe_cases = {p.id: Case(p.id, "keys", f"{p.key} = {p.value!r} ({p.label})", f"ConfigError naming {p.names}",
                              lambda f: Outcome(MISMATCH, "not run")) for p in probes}
    results: list[Result] = []
    with tempfile.TemporaryDirectory(prefix="atls-adversary-") as d:
        root = Path(d)
        with ThreadPoolExecutor(max(1, jobs)) as pool:
            batch = None
            if probes:
                folder = Path(tempfile.mkdtemp(prefix="keys-", dir=root))
                batch = pool.submit(lambda: (time.monotonic(), key_batch(probes)(folder), time.monotonic()))
            futures = [pool.submit(run_case, c, root) for c in cases]
            for f in futures:
                r = f.result()
                print(f"  {r.outcome.verdict:<18} {r.case.id} ({r.wall_s:.1f} s)", file=stream, flush=True)
                results.append(r)
            if batch is not None:
                t0, outs, t1 = batch.result()
                per = (t1 - t0) / max(1, len(probes))
                results += [Result(probe_cases[k], outs[k], per) for k in probe_cases]
    return results


def report(results: Sequence[Result], wall_s: float, stream=sys.stdout) -> int:
    """Print the table and the counts; the number of failed cases."""
    rows = [(r.case.id, r.case.defect, r.case.what, r.case.expected, r.outcome.got, r.outcome.verdict)
            for r in results]
    heads = ("id", "defect", "what", "expected", "got", "verdict")
    widths = [min(60, max([len(h)] + [len(str(row[i])) for row in rows])) for i, h in enumerate(heads)]

    def line(cells) -> str:
        return "  ".join(shorten(str(c), w).ljust(w) for c, w in zip(cells, widths)).rstrip()

    print(line(heads), file=stream)
    print("  ".join("-" * w for w in widths), file=stream)
    for row in rows:
        print(line(row), file=stream)
    counts = {v: sum(r.outcome.verdict == v for r in results) for v in (PASS, *FAILURES, SKIPPED)}
    failed = sum(counts[v] for v in FAILURES)
    print(f"\n{len(results)} cases in {wall_s:.0f} s: " + ", ".join(f"{n} {v}" for v, n in counts.items()),
          file=stream)
    print(f"tracebacks: {counts[TRACE]}; silent acceptances: {counts[SILENT]}; lost or mixed rows: {counts[ROWS]}; "
          f"failed cases: {failed}", file=stream)
    return failed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subset", choices=("ci",), help="ci: the quick subset that tests/test_adversary.py runs")
    ap.add_argument("--only", metavar="PATTERN", help="only the cases whose id matches (glob or substring)")
    ap.add_argument("--json", metavar="FILE", help="write the results to FILE")
    ap.add_argument("--jobs", type=int, default=2, help="cases at once (default 2: the machine's cores)")
    ap.add_argument("--list", action="store_true", help="list the cases and exit")
    ap.add_argument("--key-worker", metavar="FILE", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.key_worker:
        key_worker(Path(args.key_worker))
        return
    if args.list:
        probes, cli = key_cases(args.subset == "ci")
        for c in select(all_cases() + cli, args.subset, args.only):
            print(f"{c.id:<44} {c.defect:<8} {c.what}")
        print(f"+ {len(probes)} config-key probes through the parser")
        return
    print(f"adversary: {load_average(cpus=True)}", flush=True)
    t0 = time.monotonic()
    results = run_all(args.subset, args.only, args.jobs)
    wall = time.monotonic() - t0
    failed = report(results, wall)
    if args.json:
        Path(args.json).write_text(json.dumps({"wall_s": round(wall, 1), "failed": failed,
                                               "results": [r.as_dict() for r in results]}, indent=1))
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
