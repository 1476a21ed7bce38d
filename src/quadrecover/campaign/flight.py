"""One throw of a campaign: draw its scenario, fly it, turn the result into a store row.

``ThrowFlight(spec)`` is the default flight function of a campaign: a picklable callable
``fly(index) -> row dict`` that runs in a worker process (local or Dask). It never raises
for a bad throw: an exception inside the simulation becomes a row with outcome ``error``
and the exception text, so one throw cannot stop a campaign. (KeyboardInterrupt and
SystemExit do propagate: they stop the campaign, which ``--resume`` continues.)
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import time
from enum import Enum

import numpy as np

from ..analysis.limits import LimitParams, ReleaseState, recovery_bound, release_state_of
from ..geometry import tilt_angle
from .spec import CampaignSpec, run_seed

STAGES = (1, 2, 3, 4, 5)


def scenario_for(spec: CampaignSpec, index: int):
    """The ThrowScenario of throw `index`, with the campaign's faults applied."""
    from ..world.scenario import throw_for_index

    scenario = throw_for_index(spec.envelope, spec.seed, index, spec.envelope_scale)
    if spec.faults:
        scenario = apply_faults(scenario, spec.faults)
    return scenario


def world_for(spec: CampaignSpec, index: int):
    """The true world of throw ``index`` (``world.spec.WorldSpec``): its world faults (wind,
    gust, link delay), the campaign's --world-set overrides, then its spread drawn from the
    throw's seed."""
    from ..world.faults import world_overrides_for
    from ..world.spec import spread_seed, world_spec

    overrides = {**world_overrides_for(scenario_for(spec, index)), **(spec.world_overrides or {})}
    return world_spec(
        overrides or None,
        spec.vehicle_spread,
        spread_seed(run_seed(spec.seed, index)),
        spec.envelope,
    )


def true_columns(world) -> dict:
    """Store columns of a spread's draws: ``true_<section>_<name>[_i]`` (SI units)."""
    out = {}
    for key, v in world.drawn.items():
        name = key.replace(".", "_").replace("[", "_").replace("]", "")
        out[f"true_{name}"] = v
    return out


def apply_faults(scenario, faults: tuple[str, ...]):
    """Return `scenario` with the named faults enabled (``world/faults.py`` says what they are)."""
    from ..world.faults import with_faults

    return with_faults(scenario, faults)


def flatten(prefix: str, value, out: dict) -> None:
    """Scalars of a (nested) dataclass / vector as flat columns prefix_name[_i]."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        for f in dataclasses.fields(value):
            flatten(f"{prefix}_{f.name}", getattr(value, f.name), out)
    elif isinstance(value, Enum):
        out[prefix] = str(value.value)
    elif isinstance(value, (bool, np.bool_)):
        out[prefix] = int(value)
    elif isinstance(value, (int, float, np.integer, np.floating)):
        out[prefix] = value.item() if isinstance(value, np.generic) else value
    elif isinstance(value, str):
        out[prefix] = value
    elif value is None:
        out[prefix] = None
    elif isinstance(value, dict):
        for k, v in sorted(value.items()):
            flatten(f"{prefix}_{k}", v, out)
    else:
        arr = np.asarray(value)
        if arr.dtype.kind in "biuf" and arr.ndim == 1 and arr.size <= 16:
            for i, x in enumerate(arr.tolist()):
                out[f"{prefix}_{i}"] = x
        else:
            out[prefix] = json.dumps(arr.tolist()) if arr.dtype.kind in "biuf" else str(value)


def release_columns(state: ReleaseState) -> dict:
    return {
        "rel_height": state.height,
        "rel_speed": float(math.sqrt(sum(v * v for v in state.v_W))),
        "rel_vz": float(state.v_W[2]),
        "rel_rate_dps": math.degrees(math.sqrt(sum(w * w for w in state.omega_B))),
        "rel_tilt_deg": math.degrees(float(tilt_angle(np.asarray(state.q_WB, dtype=float)))),
    }


def bound_columns(state: ReleaseState, vehicle, row: dict) -> dict:
    b = recovery_bound(state, vehicle, LimitParams())
    out = {
        "bound_t_level": b.t_level,
        "bound_t_stage2": b.t_stage2,
        "bound_t_stop": b.t_stop,
        "bound_z_min": b.z_min_upper,
        "phys_unrecoverable": int(b.unrecoverable),
    }
    out["ratio_stage2"] = _ratio(row.get("dt_stage2"), b.t_stage2)
    out["ratio_stage3"] = _ratio(row.get("dt_stage3"), b.t_stop)
    return out


def _ratio(achieved, bound) -> float:
    if (
        achieved is None
        or bound is None
        or not (achieved == achieved)
        or not (bound == bound)
        or bound <= 1e-9
    ):
        return math.nan
    return float(achieved) / float(bound)


def _num(x) -> float:
    return math.nan if x is None else float(x)


def result_columns(result) -> dict:
    """Store columns of a sim.ThrowResult (outcome, stage times relative to release, metrics)."""
    outcome = result.outcome.value if isinstance(result.outcome, Enum) else str(result.outcome)
    t0 = float(result.t_release)
    row = {
        "outcome": str(outcome),
        "success": int(str(outcome) == "recovered"),
        "failure_class": str(result.failure_class or ""),
        "t_release": t0,
    }
    entries = {int(k): float(v) for k, v in (result.t_stage or {}).items() if v is not None}
    for k in STAGES:
        row[f"dt_stage{k}"] = entries[k] - t0 if k in entries else math.nan
    ordered = sorted(entries.items(), key=lambda kv: kv[1])
    for k in STAGES:
        row[f"dur_stage{k}"] = math.nan
    for (k, t), nxt in zip(ordered, ordered[1:]):
        if k in STAGES:
            row[f"dur_stage{k}"] = nxt[1] - t
    row["dt_lock"] = _num(result.t_lock) - t0 if result.t_lock is not None else math.nan
    for name, value in sorted((result.metrics or {}).items()):
        row[f"m_{name}"] = _num(value) if not isinstance(value, str) else value
    events = [[float(t), str(src), str(text)] for t, src, text in (result.events or [])]
    row["n_events"] = len(events)
    row["events"] = json.dumps(events)
    row["flown_duration"] = _num(getattr(result, "flown", None))
    return row


@contextlib.contextmanager
def linked_stack(spec: CampaignSpec, world):
    """With ``spec.link`` mavlink the throw's stack: a companion process started on a free
    loopback port (``bridge.vehicle.remote_stack``, its camera frames on the local transport
    with vision), stopped after the throw; in process: None (run_throw builds the stack)."""
    if spec.link != "mavlink":
        yield None
        return
    from ..bridge.vehicle import remote_stack

    with remote_stack(
        dict(spec.config_overrides),
        lockstep=not spec.link_realtime,
        vo=spec.vo,
        exposure=world.camera.exposure,
        binning=spec.binning,
    ) as remote:
        yield remote


def link_columns(remote) -> dict:
    """Store columns of a throw over the link: setpoint latency (ms, wall clock: IMU sample
    sent to its setpoint back) median and p99, and the setpoints that never came."""
    lat = np.array(remote.latencies) * 1e3
    return {
        "link_latency_ms_median": float(np.median(lat)) if len(lat) else math.nan,
        "link_latency_ms_p99": float(np.percentile(lat, 99)) if len(lat) else math.nan,
        "link_timeouts": int(remote.n_timeouts),
    }


class ThrowFlight:
    """fly(index) -> row: the real flight of throw `index` with ``sim.run_throw``."""

    def __init__(self, spec: CampaignSpec):
        self.spec = spec

    def __call__(self, index: int) -> dict:
        spec = self.spec
        start = time.perf_counter()
        cpu_start = time.process_time()
        row = {
            "idx": int(index),
            "seed": spec.seed,
            "run_seed": run_seed(spec.seed, index),
            "envelope": spec.envelope,
            "vo": spec.vo,
            "controller": spec.controller,
            "stop_when_decided": int(spec.stop_when_decided),
            "link": spec.link + ("-realtime" if spec.link_realtime else ""),
        }
        state = world = None
        try:
            world = world_for(spec, index)
            row.update(true_columns(world))
            scenario = scenario_for(spec, index)
            flatten("sc", scenario, row)
            state = release_state_of(scenario)
            row.update(release_columns(state))
            from ..sim import run_throw

            with linked_stack(spec, world) as remote:
                result = run_throw(
                    scenario,
                    seed=row["run_seed"],
                    vo=spec.vo,
                    controller=spec.controller,
                    duration=spec.duration,
                    record=False,
                    config_overrides=dict(spec.config_overrides) or None,
                    world=world,
                    stop_when_decided=spec.stop_when_decided,
                    binning=spec.binning,
                    stack=remote,
                )
            row.update(result_columns(result))
            if remote is not None:
                row.update(link_columns(remote))
            row["error"] = ""
        except Exception as exc:  # a bad throw is classified, never stops the campaign
            row.update({"outcome": "error", "success": 0, "failure_class": f"exception_{type(exc).__name__}"})
            row["error"] = f"{type(exc).__name__}: {exc}"[:500]
        if state is not None and world is not None:  # the physical limit of the true vehicle
            row.update(bound_columns(state, world.vehicle, row))
        row["wall_s"] = time.perf_counter() - start
        row["cpu_s"] = time.process_time() - cpu_start
        return row
