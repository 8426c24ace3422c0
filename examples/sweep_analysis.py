"""A sweep's table analysed with pandas, as one would in a notebook.

Runs a small noise sweep of the paper's experiment (two scalers, two noise amplitudes,
three seeds: 12 runs of 4 s simulated), then reads ``runs.parquet`` with pandas and
asks it the usual questions: the median and worst e_max per scaler and amplitude, how
often the torque bound was crossed, and the runs that failed.

    python examples/sweep_analysis.py [OUT]           (default: a temporary folder)
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import pandas as pd

from atls import api

SWEEP = {
    "sweep.run": "filter_noise",
    "sweep.seeds": 3,
    "sweep.noise_scale": [1.0, 2.0],
    "sweep.scaler": ["atls", "atls_lookahead"],
    "experiment.duration": 4.0,
    "experiment.name": "paper_noise_sweep",
}


def main(out: str | None = None) -> None:
    folder = Path(out) if out else Path(tempfile.mkdtemp(prefix="atls_sweep_"))
    experiment = api.load("paper_cartesian", SWEEP)
    result = api.sweep(experiment, out=folder, workers=2, force=True, progress=False)
    df = pd.read_parquet(result.table)          # the same table as result.frame()
    print(f"{len(df)} runs in {result.wall_s:.1f} s; columns: {', '.join(df.columns[:12])}, ...")

    ok = df[df.status == "ok"]
    summary = ok.groupby(["scaler", "noise_scale"]).e_max.agg(["median", "max", "count"])
    print("\ne_max [m] against the true q, per scaler and noise amplitude:")
    print(summary.to_string(float_format=lambda v: f"{v:.3g}"))

    crossed = ok.assign(crossed=ok.torque_excess > 1e-9).groupby("scaler").crossed.mean()
    print("\nshare of runs whose torque command crossed its bound:")
    print(crossed.to_string(float_format=lambda v: f"{v:.0%}"))

    worst = ok.loc[ok.e_max.idxmax(), ["scaler", "noise_scale", "seed", "e_max"]]
    print(f"\nworst run: {worst.to_dict()}")
    failed = df[df.status != "ok"]
    print(f"failed runs: {len(failed)}" + "".join(f"\n  {r.run_id}: {r.error}" for r in failed.itertuples()))


if __name__ == "__main__":
    main(*sys.argv[1:2])
