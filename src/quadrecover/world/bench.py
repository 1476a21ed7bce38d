"""Benchmarks of the world (run by ``quadrecover bench``; never asserted in tests)."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from ..benchtools import BenchResult, time_per_call
from ..vehicle import load_vehicle
from .scenario import handling_scenario
from .truth import TruthState
from .world import World, default_sensors


def _flying_world(sensors) -> World:
    v = load_vehicle()
    # level hover high above the ground: the cost of a step does not depend on the state
    # (no branches but the ground), and this one stays in the air for the whole benchmark
    s0 = TruthState(
        0.0,
        np.array([0.0, 0.0, 50.0]),
        np.array([0.1, -0.05, 0.0]),
        np.array([1.0, 0.0, 0.0, 0.0]),
        np.zeros(3),
        np.zeros(3),
        np.zeros(3),
        np.full(4, v.hover_thrust),
    )
    return World(None, v, sensors, np.random.default_rng(0), initial_state=s0)


def _mean_per_step(
    name: str, w: World, cmd, steps: int, reps: int, clock=time.perf_counter, note="aim <= 30 us"
) -> BenchResult:
    """Median over ``reps`` runs of the mean time per step of ``steps`` steps (sensor samples spread evenly)."""
    per = []
    for _ in range(reps):
        t0 = clock()
        for _ in range(steps):
            w.step(cmd)
        per.append((clock() - t0) / steps * 1e6)
    per.sort()
    return BenchResult(name, per[len(per) // 2], per[int(0.9 * (len(per) - 1))], "us", reps, note)


# One throw world flown until it lies on the ground: every compiled kernel runs at least once
# (hand-held lag, release, RK4, IMU, range, ground contact).
_FIRST_USE = """
import time
t0 = time.perf_counter()
import numpy as np
from quadrecover.vehicle import load_vehicle
from quadrecover.world.scenario import throw_for_index
from quadrecover.world.world import World, default_sensors
t1 = time.perf_counter()
v = load_vehicle()
w = World(throw_for_index("indoor", 0, 0), v, default_sensors(), np.random.default_rng(0))
cmd = np.full(4, v.thrust_min)
while not (w.t > w.t_release and w.ground_contact):
    w.step(cmd)
w.truth
print(t1 - t0, time.perf_counter() - t1)
"""


def first_use_seconds(cache_dir: str) -> tuple[float, float]:
    """(import s, first throw until ground contact s) in a fresh interpreter with numba's cache in ``cache_dir``."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run(
        [sys.executable, "-c", _FIRST_USE], env=env, capture_output=True, text=True, check=True
    )
    a, b = out.stdout.split()
    return float(a), float(b)


def jit_benchmarks() -> list[BenchResult]:
    """First use of the compiled world in a fresh process: empty numba cache (compiles) and filled cache (loads)."""
    with tempfile.TemporaryDirectory() as d:
        cold = first_use_seconds(d)
        warm = first_use_seconds(d)
    note = "one throw world until ground contact (~1.3 s held + fall), incl. its own simulation time"
    return [
        BenchResult(
            "world: import of the world modules (numba included)", warm[0], warm[0], "s", 1, "fresh process"
        ),
        BenchResult(
            "world: first use, empty numba cache (compiles every kernel)", cold[1], cold[1], "s", 1, note
        ),
        BenchResult("world: first use, numba cache on disk (loads)", warm[1], warm[1], "s", 1, note),
    ]


def run_benchmarks(n: int = 20000) -> list[BenchResult]:
    v = load_vehicle()
    cmd = np.full(4, v.hover_thrust)
    results = []
    w = _flying_world(default_sensors())
    results.append(
        time_per_call(
            "world: physics RK4 step + IMU 500 Hz + range 200 Hz (1 kHz)",
            lambda: w.step(cmd),
            n,
            "aim <= 30 us; median over steps with and without samples",
        )
    )
    w = _flying_world(default_sensors())
    results.append(
        _mean_per_step(
            "world: mean per step, RK4 + IMU + range over 1 s simulated",
            w,
            cmd,
            1000,
            20,
            note="x 1000 = us per simulated s; aim: a few ms per simulated s",
        )
    )
    # CPU time of this process: less disturbed than wall time when the machine is shared
    results.append(
        _mean_per_step(
            "world: mean per step, RK4 + IMU + range, CPU time",
            w,
            cmd,
            1000,
            20,
            time.process_time,
            note="x 1000 = us per simulated s",
        )
    )
    w = _flying_world([])
    results.append(time_per_call("world: physics RK4 step, no sensors (1 kHz)", lambda: w.step(cmd), n))
    w = World(
        handling_scenario(600.0, np.random.default_rng(1)), v, default_sensors(), np.random.default_rng(0)
    )
    results.append(
        time_per_call(
            "world: hand-held step + sensors (1 kHz)",
            lambda: w.step(cmd),
            n // 4,
            "the hand's path (scenario.py) dominates",
        )
    )
    results.extend(jit_benchmarks())
    return results


if __name__ == "__main__":
    for r in run_benchmarks():
        print(f"{r.name}: median {r.median:.2f} {r.unit}, p90 {r.p90:.2f} {r.unit} ({r.note})")
