"""A cheap deterministic stand-in for a flight, to test the campaign machinery.

``FakeFlight`` produces rows with the same columns as ``ThrowFlight`` (scenario, release
state, outcome, stage times, metrics, bounds) from ``default_rng([seed, index])`` in
microseconds, so resume, executors and reports can be tested without the simulator. It is
not a model of anything: its numbers only need to look like a campaign's. It can also
misbehave on purpose: sleep per throw, raise KeyboardInterrupt at a given index (a Ctrl-C),
or raise an ordinary exception (a broken throw).
"""

from __future__ import annotations

import json
import math
import time

import numpy as np

from .spec import CampaignSpec, run_seed

ENVELOPE_MAX = {"indoor": (650.0, 3.6), "outdoor": (800.0, 6.0)}  # deg/s, m/s (the paper's)
FAILURES = ("vision_never_initialised", "ground_contact_stage1", "ground_contact_stage2", "timeout_stage3")


class FakeFlight:
    def __init__(
        self,
        spec: CampaignSpec,
        *,
        delay: float = 0.0,
        interrupt_at: int | None = None,
        raise_at: int | None = None,
    ):
        self.spec = spec
        self.delay = delay  # s of wall time per throw
        self.interrupt_at = interrupt_at  # index at which KeyboardInterrupt is raised
        self.raise_at = raise_at  # index at which RuntimeError is raised

    def __call__(self, index: int) -> dict:
        spec = self.spec
        if index == self.interrupt_at:
            raise KeyboardInterrupt(f"fake interrupt at throw {index}")
        if index == self.raise_at:
            raise RuntimeError(f"fake failure at throw {index}")
        if self.delay:
            time.sleep(self.delay)
        rng = np.random.default_rng([spec.seed, index])
        rate_max, speed_max = ENVELOPE_MAX[spec.envelope]
        rate = rng.uniform(0.0, rate_max)
        speed = rng.uniform(0.0, speed_max)
        tilt = math.degrees(math.acos(rng.uniform(-1.0, 1.0)))
        height = rng.uniform(1.0, 2.0)
        baseline = spec.controller == "ardupilot"
        p = 0.97 - 0.2 * rate / 800.0 - 0.15 * speed / 6.0 - 0.1 * tilt / 180.0 - (0.3 if baseline else 0.0)
        ok = bool(rng.uniform() < p)
        t_release = 1.0 + rng.uniform(0.0, 0.5)
        durations = rng.gamma(4.0, [0.08, 0.12, 0.3, 0.4])
        entries = t_release + 0.01 + np.concatenate([[0.0], np.cumsum(durations)])
        reached = 5 if ok else int(rng.integers(1, 5))
        row = {
            "idx": int(index),
            "seed": spec.seed,
            "run_seed": run_seed(spec.seed, index),
            "envelope": spec.envelope,
            "vo": spec.vo,
            "controller": spec.controller,
            "sc_release_height": height,
            "rel_height": height,
            "rel_speed": speed,
            "rel_vz": speed * rng.uniform(-0.3, 1.0),
            "rel_rate_dps": rate,
            "rel_tilt_deg": tilt,
            "outcome": "recovered" if ok else ("crashed" if rng.uniform() < 0.6 else "timeout"),
            "success": int(ok),
            "failure_class": "" if ok else FAILURES[int(rng.integers(len(FAILURES)))],
            "t_release": t_release,
        }
        for k in range(1, 6):
            row[f"dt_stage{k}"] = float(entries[k - 1] - t_release) if k <= reached else math.nan
            row[f"dur_stage{k}"] = float(durations[k - 1]) if k < reached else math.nan
        row["dt_lock"] = row["dt_stage5"]
        row["m_height_lost"] = float(rng.uniform(0.0, 1.0))
        row["m_peak_acc_imu"] = float(rng.uniform(10.0, 45.0))
        row["m_peak_acc_truth"] = row["m_peak_acc_imu"] * 0.95
        row["m_peak_rate_imu"] = math.radians(rate) * 1.05
        row["m_peak_rate_truth"] = math.radians(rate)
        row["m_peak_speed_truth"] = speed * 1.1
        row["m_att_err_rms_deg"] = float(rng.uniform(0.2, 3.0))
        row["bound_t_level"] = 0.05 + 0.2 * tilt / 180.0
        row["bound_t_stage2"] = 0.8 * row["bound_t_level"]
        row["bound_t_stop"] = row["bound_t_level"] + 0.3
        row["bound_z_min"] = height - 0.3
        row["phys_unrecoverable"] = 0
        row["ratio_stage2"] = row["dt_stage2"] / row["bound_t_stage2"]
        row["ratio_stage3"] = row["dt_stage3"] / row["bound_t_stop"]
        row["n_events"] = reached
        row["events"] = json.dumps(
            [[float(entries[k]), "supervisor", f"stage {k + 1}"] for k in range(reached)]
        )
        row["error"] = ""
        row["wall_s"] = self.delay
        return row
