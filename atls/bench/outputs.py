"""The bench's folder ``DIR/<suite>/``: the resumable table, and the report published all at once.

The table ``runs.parquet`` is written as runs finish (an interrupted bench keeps
it; ``--resume`` runs only what is missing).  The report's files
(:func:`output_names`: ``leaderboard.json``, ``leaderboard.parquet``,
``report.html``, one ``<experiment>.rrd`` each, and ``summary.json``, the marker of a
finished report, last) are written into a staging folder and published together
(:func:`atls.outputs.atomic.staged`): a folder holds a finished report exactly when it holds
``summary.json``.  A bench that starts again (``--resume`` or ``--force``) first
removes the earlier report, so that an interrupted one never leaves a report that
does not match its table.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

from atls.core.errors import ConfigError, OutputExists, WriteError
from atls.outputs.atomic import MARKER, atomic_path, write_json
from atls.sweep.table import TABLE_NAME, read_table, write_table
from atls.sweep.worker import JOB_KEY

__all__ = ["output_names", "open_table", "write_report_files", "TABLE_NAME"]


def output_names(suite) -> list[str]:
    """The report's files (the table is not one of them), :data:`atls.outputs.atomic.MARKER` among them."""
    return [MARKER, "leaderboard.json", "leaderboard.parquet", "report.html",
            *(f"{e.name}.rrd" for e in suite.experiments)]


def _check_hashes(table: Path, kept: list[dict], jobs: dict) -> None:
    for r in kept:
        job = jobs.get(r.get(JOB_KEY))
        if job is not None and r.get("config_hash") not in (None, job.config_hash):
            raise ConfigError(table, "", f"holds runs of experiment {r[JOB_KEY]!r} for a different config "
                              f"({r['config_hash']}, now {job.config_hash}): the experiment or the suite's "
                              "overrides changed; pass --force to start over (or --out to write elsewhere)")


def open_table(out_dir: Path, suite, jobs: dict, force: bool, resume: bool) -> tuple[Path, list[dict]]:
    """The table to write and the rows an earlier bench left in it (``resume``); refuses an earlier
    bench's folder without ``force`` or ``resume``, and removes the earlier report (see the module text)."""
    names = output_names(suite)
    existing = [n for n in (TABLE_NAME, MARKER) if (out_dir / n).exists()]
    if existing and not (force or resume):
        raise OutputExists(f"{out_dir} already holds {', '.join(existing)} from an earlier bench; pass --resume to "
                           "run only what is missing, --force to start over, or --out to write elsewhere")
    table = out_dir / TABLE_NAME
    kept = read_table(table) if resume and not force and table.exists() else []
    _check_hashes(table, kept, jobs)
    gone = ([table] if force else []) + [out_dir / n for n in names]
    for p in sorted(gone, key=lambda p: p.name != MARKER):  # the marker first: no half-removed report
        with contextlib.suppress(FileNotFoundError):
            p.unlink()
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WriteError(out_dir, exc.strerror or str(exc)) from None
    return table, kept


def write_report_files(stage: Path, leaderboard, html: str, summary: dict[str, Any]) -> list[Path]:
    """``leaderboard.json``, ``leaderboard.parquet``, ``report.html`` and (last) ``summary.json`` into
    ``stage`` (the recordings are written before, by the caller)."""
    doc = leaderboard.as_json()
    write_json(stage / "leaderboard.json", doc)
    write_table(stage / "leaderboard.parquet", leaderboard.rows(),
                {"suite": leaderboard.suite, "rule": doc["rule"], "path_lost": doc["path_lost"],
                 "ranking": doc["ranking"]})
    with atomic_path(stage / "report.html") as tmp:
        tmp.write_text(html, encoding="utf-8")
    write_json(stage / MARKER, summary)
    return [stage / n for n in (MARKER, "leaderboard.json", "leaderboard.parquet", "report.html")]
