"""Re-fly throws of a campaign over MAVLink and compare their outcomes with the stored ones:
``python -m quadrecover.bridge.compare CAMPAIGN_DIR N [--realtime] [--out FILE.jsonl]``.

The campaign must have been flown with ``--set stack.output=rates_thrust`` (what the link
carries). Each of throws 0..N-1 is flown in its own world with a fresh companion process
(``bridge.vehicle.remote_stack``), two at a time in lock-step, one at a time in real time;
one JSON line per throw (outcome, failure class, stored outcome, wall time, setpoint latency
median and p99 in ms, timeouts), then a summary line.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path


def fly(campaign: str, index: int, realtime: bool) -> dict:
    import numpy as np

    from ..campaign.store import load_scenario
    from ..sim import run_throw
    from .vehicle import remote_stack

    scenario, settings = load_scenario(campaign, index)
    if (settings["config_overrides"] or {}).get("stack.output") != "rates_thrust":
        raise SystemExit(f"{campaign}: flown without --set stack.output=rates_thrust")
    t0 = time.time()
    with remote_stack(settings["config_overrides"], lockstep=not realtime) as remote:
        r = run_throw(scenario, stack=remote, **settings)
    lat = np.array(remote.latencies) * 1e3
    return {
        "index": index,
        "outcome": r.outcome.value,
        "failure_class": r.failure_class,
        "wall_s": time.time() - t0,
        "latency_ms_median": float(np.median(lat)) if len(lat) else None,
        "latency_ms_p99": float(np.percentile(lat, 99)) if len(lat) else None,
        "timeouts": remote.n_timeouts,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m quadrecover.bridge.compare", description=__doc__.split("\n")[0]
    )
    p.add_argument("campaign", type=Path)
    p.add_argument("n", type=int)
    p.add_argument("--realtime", action="store_true")
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    from ..campaign.store import ResultStore

    with ResultStore(args.campaign / "throws.sqlite") as store:
        df = store.frame()
    stored = dict(zip(df["idx"].astype(int), df["outcome"]))
    out = open(args.out, "a") if args.out else None  # noqa: SIM115
    same = 0
    with ProcessPoolExecutor(1 if args.realtime else 2) as ex:
        for res in ex.map(fly, [str(args.campaign)] * args.n, range(args.n), [args.realtime] * args.n):
            res["stored_outcome"] = stored.get(res["index"])
            same += res["outcome"] == res["stored_outcome"]
            line = json.dumps(res)
            print(line, flush=True)
            if out:
                print(line, file=out, flush=True)
    print(json.dumps({"throws": args.n, "same_outcome": same}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
