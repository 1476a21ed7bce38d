"""Benchmarks of the on-board 500 Hz path (``quadrecover bench``; never asserted in tests).

The budget: one on-board tick (attitude estimator, height filter, supervisor,
controllers, allocation) <= 50 µs median on this machine; the paper ran its estimator and
controllers at 500 Hz (2 ms) on a 1.7 GHz ARM.
"""

from __future__ import annotations

import math

import numpy as np

from ..benchtools import BenchResult, time_per_call
from ..messages import ImuSample, RangeSample
from ..vehicle import G, load_vehicle
from . import tick as tk
from .control.allocation import Mixer, allocate_thrusts
from .control.attitude import attitude_rates
from .stack import OnboardConfig, OnboardStack

IMU_DT = 0.002  # s, 500 Hz


def _samples(rng: np.random.Generator, t0: float, n: int, gyro, acc, noise: float = 0.0) -> list[ImuSample]:
    g = np.asarray(gyro, dtype=float)
    a = np.asarray(acc, dtype=float)
    return [
        ImuSample(t0 + IMU_DT * (k + 1), g + rng.normal(0.0, noise * 0.01, 3), a + rng.normal(0.0, noise, 3))
        for k in range(n)
    ]


def stack_in_stage(stage: int, rng: np.random.Generator) -> tuple[OnboardStack, float]:
    """An OnboardStack driven by synthetic IMU/range messages into stage 0 (held), 1 (tumbling) or 3."""
    stack = OnboardStack(load_vehicle(), OnboardConfig.load())
    t = 0.0
    for s in _samples(rng, t, 500, (0, 0, 0), (0, 0, G), noise=0.05):  # held still: attitude init
        stack.update_imu(s)
    t = s.t
    if stage == 0:
        return stack, t
    for s in _samples(rng, t, 40, (8.0, 6.0, 2.0), (0, 0, 1.0)):  # released, tumbling: launch
        stack.update_imu(s)
    t = s.t
    if stage >= 3:
        for s in _samples(rng, t, 40, (-8.0, -6.0, -2.0), (0, 0, 1.0)):  # turned back to level
            stack.update_imu(s)
        t = s.t
        for k, s in enumerate(_samples(rng, t, 400, (0, 0, 0), (0, 0, G), noise=0.05)):  # level
            stack.update_imu(s)
            if k % 2 == 0:
                stack.update_range(RangeSample(s.t, 1.0))
        t = s.t
    return stack, t


def _tick_bench(name: str, stage: int, gyro, acc, n: int, note: str) -> BenchResult:
    rng = np.random.default_rng(0)
    stack, t = stack_in_stage(stage, rng)
    samples = iter(_samples(rng, t, n + 100, gyro, acc, noise=0.05))
    update = stack.update_imu
    res = time_per_call(name, lambda: update(next(samples)), n, note)
    if int(stack.stage) != stage:
        note = f"{note} (ended in stage {int(stack.stage)}, not {stage})"
        res = BenchResult(res.name, res.median, res.p90, res.unit, res.n, note)
    return res


def _kernel_bench(stack: OnboardStack, t: float, n: int) -> BenchResult:
    """tick.stack_tick alone on the stack's vector, called from Python (what update_imu
    spends beyond its wrapper; the compiled flight loop calls it without the call overhead)."""
    b = stack.kernel
    clock = [t]

    def tick():
        clock[0] += IMU_DT
        tk.stack_tick(b, clock[0], 0.001, -0.002, 0.0005, 0.02, -0.01, G)

    res = time_per_call("on-board tick, stage 3, the compiled kernel alone (tick.stack_tick)", tick, n)
    return BenchResult(res.name, res.median, res.p90, res.unit, res.n, f"in stage {int(stack.stage)}")


def run_benchmarks() -> list[BenchResult]:
    n = 20000
    out = [
        _tick_bench(
            "on-board tick, stage 3 (estimator+height+supervisor+control+allocation)",
            3,
            (0, 0, 0),
            (0, 0, G),
            n,
            "aim <= 50 us median",
        ),
        _tick_bench(
            "on-board tick, stage 1 tumbling at 800 deg/s (saturated allocation)",
            1,
            (10.0, 8.0, 3.0),
            (0, 0, 1.2),
            2000,
            "aim <= 50 us median",
        ),
        _tick_bench(
            "on-board tick, held (launch detection (29) and its fast window running)",
            0,
            (0, 0, 0),
            (0, 0, G),
            n,
            "aim <= 50 us median",
        ),
    ]
    rng = np.random.default_rng(1)
    stack, t = stack_in_stage(3, rng)
    out.append(_kernel_bench(stack, t, n))
    out.append(
        time_per_call("on-board telemetry() record", stack.telemetry, n, "per IMU tick in the sim log")
    )
    gains = stack.config.control.attitude
    q = (math.cos(1.3), math.sin(1.3) * 0.6, math.sin(1.3) * 0.8, 0.0)
    out.append(
        time_per_call(
            "attitude controller (10)-(20), heading locked",
            lambda: attitude_rates(q, (0.5, -0.3, 9.81), 0.4, gains),
            n,
        )
    )
    mixer = Mixer.of(stack.vehicle)
    out.append(
        time_per_call(
            "allocation (6)-(7), saturated", lambda: allocate_thrusts(9.81, (0.3, -0.2, 0.05), mixer), n
        )
    )
    return out


if __name__ == "__main__":
    for r in run_benchmarks():
        print(f"{r.name:80s} median {r.median:8.2f} {r.unit}  p90 {r.p90:8.2f}  {r.note}")
