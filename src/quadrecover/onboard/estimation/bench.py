"""Timing of the 500 Hz estimator path: attitude (22)–(26), height (27)–(28), launch (29).

``run_benchmarks()`` is wired into ``quadrecover bench`` by the lead. Aim: a few µs per call
on this machine (the paper's whole on-board tick had 2 ms at 500 Hz on a 1.7 GHz ARM).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ...benchtools import BenchResult, time_per_call
from ...messages import ImuSample, RangeSample
from ...vehicle import load_vehicle
from ..recovery.launch import LaunchDetector
from .attitude import AttitudeEstimator
from .height import HeightFilter
from .params import load_estimation_params

DT = 0.002  # s, 500 Hz


def run_benchmarks(n: int = 20000) -> list[BenchResult]:
    rng = np.random.default_rng(0)
    est_p = load_estimation_params()
    # a hand-held-like stream: gated samples (correction runs) alternate with moving ones
    m = 1024
    gyro = rng.normal(0.0, 0.3, (m, 3))
    acc = np.array([0.0, 0.0, 9.81]) + rng.normal(0.0, 0.5, (m, 3))
    samples = [ImuSample(k * DT, gyro[k], acc[k]) for k in range(m)]
    results = []

    att = AttitudeEstimator(est_p.attitude)
    state = {"k": 0}

    def att_step():
        k = state["k"]
        s = samples[k % m]
        s.t = k * DT
        att.update_imu(s)
        state["k"] = k + 1

    results.append(time_per_call("attitude update_imu (22)-(26)", att_step, n, "aim a few us"))

    hf = HeightFilter(est_p.height)
    hf.initialize(1.0, 0.0)
    q = np.array([0.99, 0.05, -0.05, 0.1])
    q /= np.linalg.norm(q)
    rs = RangeSample(0.0, 1.0)

    def height_step():
        hf.predict(HeightFilter.vertical_acceleration(acc[0], q), DT)
        hf.update_range(rs, q)

    results.append(
        time_per_call("height vertical acc + predict (27) + update (28)", height_step, n, "aim a few us")
    )

    for comp in (False, True):
        det = LaunchDetector(replace(est_p.launch, lever_arm_compensation=comp), load_vehicle().inertia)
        st = {"k": 0}

        def launch_step(det=det, st=st):
            k = st["k"]
            s = samples[k % m]
            s.t = k * DT
            det.update_imu(s)
            st["k"] = k + 1

        name = "launch update_imu (29)" + (" lever-arm compensated" if comp else " as written")
        results.append(time_per_call(name, launch_step, n, "aim a few us"))
    return results


if __name__ == "__main__":
    for r in run_benchmarks():
        print(f"{r.name:<52} median {r.median:6.2f} {r.unit}  p90 {r.p90:6.2f} {r.unit}  ({r.note})")
