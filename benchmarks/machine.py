"""What the benchmarks print about the machine they ran on: the load that other processes put on it."""

from __future__ import annotations

import os


def load_average(cpus: bool = False) -> str:
    """``load average 1m 5m 15m``, with the CPU count when ``cpus``: printed before and after each
    benchmark, since other processes take cores from it."""
    la = os.getloadavg()
    text = f"load average {la[0]:.2f} {la[1]:.2f} {la[2]:.2f}"
    return f"{text} ({os.cpu_count()} CPUs)" if cpus else text
