"""The sweep's table: one row per run, one Parquet file, readable with pandas.

``write_table(path, rows)`` writes atomically (a half-written table never
replaces a good one); ``read_table(path)`` gives the rows back as dicts, and
``pandas.read_parquet(path)`` reads the same file as a DataFrame.  Column
types are inferred from the values (strings, booleans, integers, floats);
``options`` and other structured values are JSON strings.  The file's own metadata
(``read_metadata``) says what produced it: the experiment, its config hash, the
versions of atls and the libraries, the filter core; a run table (sweep, bench) also its
format (:data:`TABLE_FORMAT`, ``table_format``), which a resumed sweep checks.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from atls.outputs.atomic import atomic_path

__all__ = ["TABLE_NAME", "TIMING_COLUMNS", "STRING_COLUMNS", "TABLE_FORMAT", "write_table", "read_table",
           "read_metadata"]

_META_KEY = b"atls"

TABLE_NAME = "runs.parquet"
TABLE_FORMAT = 3
"""The format of a run table's rows: 3 adds the interface check's figures (``tau_rate_max_ratio`` ...
``interface_rejected`` of :class:`atls.experiment.metrics.RunMetrics`, which the bench ranks by); 2
records each row's ``settings`` and ``retry`` (1, unrecorded: the rows of atls before them).  A
resumed sweep refuses a table of another format: its rows would be judged without what they lack."""
TIMING_COLUMNS = ("wall_s", "realtime_factor")
"""Columns that depend on the machine, not on the run's parameters."""
STRING_COLUMNS = frozenset({"run_id", "config_hash", "settings", "status", "error", "scaler", "name", "options",
                            "noise_kind", "warnings", "filter_core"})


def _columns(rows: list[dict]) -> list[str]:
    return list(dict.fromkeys(k for r in rows for k in r))


def _array(name: str, values: list[Any]) -> pa.Array:
    present = [v for v in values if v is not None]
    if name in STRING_COLUMNS:
        return pa.array([None if v is None else str(v) for v in values], type=pa.string())
    if not present:
        return pa.array(values, type=pa.null())
    if all(isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.bool_())
    if all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.int64())
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.array([None if v is None else float(v) for v in values], type=pa.float64())
    return pa.array([None if v is None else str(v) for v in values], type=pa.string())


def write_table(path: Path, rows: list[dict], metadata: dict[str, Any] | None = None) -> None:
    """``rows`` into the Parquet file ``path``, atomically; ``metadata`` (JSON-able) goes into the file."""
    cols = _columns(rows)
    table = pa.table({c: _array(c, [r.get(c) for r in rows]) for c in cols})
    if metadata:
        table = table.replace_schema_metadata({_META_KEY: json.dumps(metadata, default=str).encode()})
    with atomic_path(Path(path)) as tmp:
        pq.write_table(table, tmp)


def read_table(path: Path) -> list[dict]:
    return pq.read_table(Path(path)).to_pylist()


def read_metadata(path: Path) -> dict[str, Any]:
    """What :func:`write_table` recorded of the file's origin (empty when nothing was)."""
    meta = pq.read_schema(Path(path)).metadata or {}
    return json.loads(meta[_META_KEY]) if _META_KEY in meta else {}
