"""Benchmarks of the campaign room (``quadrecover bench`` collects ``run_benchmarks``)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from ..benchtools import BenchResult, time_per_call


def run_benchmarks() -> list[BenchResult]:
    from ..analysis.limits import ReleaseState, recovery_bound
    from ..vehicle import load_vehicle
    from .fake import FakeFlight
    from .runner import run_campaign
    from .spec import CampaignSpec
    from .store import ResultStore

    out = []
    vehicle = load_vehicle()
    state = ReleaseState(1.5, (1.0, 0.0, -2.0), (0.0, 1.0, 0.0, 0.0), (8.0, 3.0, 1.0))
    out.append(
        time_per_call(
            "physical-limit bound of one throw (limits.recovery_bound)",
            lambda: recovery_bound(state, vehicle),
            50,
        )
    )
    spec = CampaignSpec(envelope="outdoor", throws=2000, seed=0)
    fly = FakeFlight(spec)
    with tempfile.TemporaryDirectory() as d:
        store = ResultStore(Path(d) / "s.sqlite")
        counter = iter(range(10**9))
        out.append(
            time_per_call(
                "store: append one throw row (SQLite, own transaction)",
                lambda: store.append(fly(next(counter))),
                300,
                "excludes the flight",
            )
        )
        store.close()
        t0 = time.perf_counter()
        run_campaign(spec, Path(d) / "c", fly=fly, workers=1, progress=False)
        wall = time.perf_counter() - t0
    out.append(
        BenchResult(
            "campaign overhead with a no-op flight (serial)",
            60.0 * spec.throws / wall,
            60.0 * spec.throws / wall,
            "throws/min",
            1,
            "upper bound on campaign throughput",
        )
    )
    return out
