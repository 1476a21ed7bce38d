"""Small timing helpers shared by the benchmark functions of each room.

Benchmarks are not tests (machines here are shared and noisy): ``quadrecover bench`` runs
every room's ``run_benchmarks()`` and prints medians, so ratios are measured in one run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class BenchResult:
    name: str  # what was timed, e.g. "physics RK4 step + sensors"
    median: float  # in `unit`
    p90: float  # in `unit`
    unit: str  # "us" per call, or "x real time"
    n: int  # number of timed calls
    note: str = ""  # the target it is compared with, e.g. "aim <= 30 us"


def time_per_call(
    name: str, fn: Callable[[], object], n: int, note: str = "", warmup: int = 10
) -> BenchResult:
    """Median and p90 wall time of ``fn()`` in microseconds over ``n`` calls."""
    for _ in range(warmup):
        fn()
    samples = np.empty(n)
    clock = time.perf_counter
    for i in range(n):
        t0 = clock()
        fn()
        samples[i] = clock() - t0
    samples *= 1e6
    return BenchResult(name, float(np.median(samples)), float(np.percentile(samples, 90)), "us", n, note)
