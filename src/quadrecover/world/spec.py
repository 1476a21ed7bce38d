"""What the world is built from: its true vehicle, sensors, ground, wind and link, apart from
what the on-board stack believes.

The stack's belief is its own parameter files (vehicle.yaml for its mixer and inertia,
estimation.yaml, control.yaml) and its ``--set`` overrides. The world's truth starts from
the nominal files (vehicle.yaml, sensors.yaml, world.yaml, sim.yaml's link latency), then
``--world-set`` overrides (dotted keys over the sections of ``SECTIONS``), then, with
``spread="realistic"``, a draw from params/spread.yaml, deterministic from the throw's seed.
``sim.run_throw`` builds the world from a ``WorldSpec`` and the stack from its own files:
nothing drawn here reaches the stack.

A centre-of-mass offset moves the body origin of the dynamics, so the true IMU lever arm,
range-sensor offset and camera position (measured from the centre of mass) move by minus that
offset.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config import PARAMS_DIR, ConfigError, from_mapping, load_yaml, merge_overrides
from ..vehicle import VehicleParams
from .autopilot import AutopilotParams
from .camera import CameraParams
from .imu import ImuParams
from .rangefinder import RangefinderParams
from .world import WorldParams

# --world-set sections and the files their nominal values come from
SECTIONS = {
    "vehicle": "vehicle.yaml",
    "imu": "sensors.yaml",
    "rangefinder": "sensors.yaml",
    "ground": "world.yaml",
    "wind": "world.yaml",
    "hand": "world.yaml",
    "link": "sim.yaml",  # link.latency: s, on-board command to motor
    "camera": "camera.yaml",  # the rendering camera (the stack's calibration is vision.yaml)
    "autopilot": "autopilot.yaml",  # the flight controller of a rates_thrust stack (world/autopilot.py)
}
SPREADS = ("none", "realistic")
SPREAD_YAML = PARAMS_DIR / "spread.yaml"
_HOW = ("scale", "set", "add", "horizontal")
_DISTS = ("uniform", "normal")


@dataclass(frozen=True)
class WorldSpec:
    """The true world of one run (see the module doc)."""

    vehicle: VehicleParams
    imu: ImuParams
    rangefinder: RangefinderParams
    world: WorldParams
    link_latency: float  # s
    camera: CameraParams  # the camera that renders the frames (with vision)
    autopilot: AutopilotParams  # the flight controller a rates_thrust stack commands
    drawn: dict[str, float] = field(default_factory=dict)  # the spread's values, flat (``true_*`` columns)


def nominal_data() -> dict[str, Any]:
    """The world's nominal parameters, by section (a fresh copy)."""
    vehicle = load_yaml(PARAMS_DIR / "vehicle.yaml")
    sensors = load_yaml(PARAMS_DIR / "sensors.yaml")
    world = load_yaml(PARAMS_DIR / "world.yaml")
    sim = load_yaml(PARAMS_DIR / "sim.yaml")
    camera = load_yaml(PARAMS_DIR / "camera.yaml")
    autopilot = load_yaml(PARAMS_DIR / "autopilot.yaml")
    return {
        "vehicle": vehicle.get("vehicle", vehicle),
        "imu": sensors["imu"],
        "rangefinder": sensors["rangefinder"],
        "ground": world["ground"],
        "wind": world["wind"],
        "hand": world["hand"],
        "link": {"latency": sim["sim"]["link_latency"]},
        "camera": camera["camera"],
        "autopilot": autopilot["autopilot"],
    }


def check_world_overrides(overrides: Mapping[str, Any] | None) -> None:
    """A ConfigError naming the key if a --world-set key or value is not valid."""
    world_spec(overrides)


def world_spec(
    overrides: Mapping[str, Any] | None = None,
    spread: str = "none",
    seed: int = 0,
    envelope: str = "outdoor",
) -> WorldSpec:
    """The true world: nominal, then ``overrides`` (dotted keys, e.g. ``{"vehicle.mass": 0.52}``),
    then the spread's draw for ``envelope`` from ``seed``."""
    if spread not in SPREADS:
        raise ConfigError(f"vehicle spread must be one of {', '.join(SPREADS)}, got {spread!r}")
    data = nominal_data()
    if overrides:
        for key in overrides:
            if str(key).split(".")[0] not in SECTIONS:
                raise ConfigError(f"world-set {key}: unknown section (one of {', '.join(SECTIONS)})")
        data = merge_overrides(data, overrides, "world-set ")
    drawn: dict[str, float] = {}
    if spread == "realistic":
        draw_spread(data, load_spread(nominal=data), np.random.default_rng(seed), envelope, drawn)
        off = data["vehicle"]["com_offset"]  # the body origin moves to the true centre of mass
        for sec, key in (("imu", "lever_arm_B"), ("rangefinder", "offset_B"), ("camera", "t_BC")):
            data[sec][key] = [float(r) - float(c) for r, c in zip(data[sec][key], off)]
    latency = data["link"].pop("latency", None)
    if data["link"]:
        raise ConfigError(f"world-set link: unknown key(s) {', '.join(sorted(data['link']))} (only latency)")
    if not (isinstance(latency, (int, float)) and not isinstance(latency, bool) and 0.0 <= latency < 1.0):
        raise ConfigError(f"world-set link.latency must be a time in [0, 1) s, got {latency!r}")
    return WorldSpec(
        vehicle=from_mapping(VehicleParams, data["vehicle"], "vehicle"),
        imu=from_mapping(ImuParams, data["imu"], "imu"),
        rangefinder=from_mapping(RangefinderParams, data["rangefinder"], "rangefinder"),
        world=from_mapping(WorldParams, {k: data[k] for k in ("ground", "wind", "hand")}, "world"),
        link_latency=float(latency),
        camera=from_mapping(CameraParams, data["camera"], "camera"),
        autopilot=from_mapping(AutopilotParams, data["autopilot"], "autopilot"),
        drawn=drawn,
    )


def load_spread(path: str | Path | None = None, nominal: dict | None = None) -> list[dict[str, Any]]:
    """The lines of params/spread.yaml's ``realistic`` spread, checked against the world's
    parameters ``nominal`` (``nominal_data()`` if None)."""
    doc = load_yaml(path or SPREAD_YAML)
    lines = doc.get("realistic")
    if not isinstance(lines, list) or not lines:
        raise ConfigError(f"{path or SPREAD_YAML}: 'realistic' must be a list of draws")
    nominal = nominal if nominal is not None else nominal_data()
    for i, line in enumerate(lines):
        where = f"spread line {i + 1} ({line.get('key', '?') if isinstance(line, dict) else '?'})"
        if not isinstance(line, dict):
            raise ConfigError(f"{where}: must be a mapping")
        unknown = set(line) - {"key", "how", "dist", "per_axis", "envelopes", "why"}
        if unknown:
            raise ConfigError(f"{where}: unknown field(s) {', '.join(sorted(unknown))}")
        sec, _, name = str(line.get("key", "")).partition(".")
        if sec not in nominal or name not in nominal[sec]:
            raise ConfigError(f"{where}: key must be a world parameter (section.name)")
        if line.get("how") not in _HOW:
            raise ConfigError(f"{where}: how must be one of {', '.join(_HOW)}")
        dist = line.get("dist")
        if not (isinstance(dist, list) and len(dist) == 3 and dist[0] in _DISTS):
            raise ConfigError(f"{where}: dist must be [uniform, lo, hi] or [normal, mean, std]")
        a, b = float(dist[1]), float(dist[2])
        bad_bounds = a > b if dist[0] == "uniform" else b < 0.0
        if not (math.isfinite(a) and math.isfinite(b)) or bad_bounds:
            raise ConfigError(f"{where}: dist bounds {dist[1:]} are not valid")
        if not str(line.get("why", "")).strip():
            raise ConfigError(f"{where}: says why (field 'why')")
    return lines


def _draw(rng: np.random.Generator, dist: list, n: int) -> np.ndarray:
    kind, a, b = dist[0], float(dist[1]), float(dist[2])
    return rng.uniform(a, b, n) if kind == "uniform" else rng.normal(a, b, n)


def draw_spread(data: dict, lines: list[dict], rng: np.random.Generator, envelope: str, drawn: dict) -> None:
    """Apply the spread's lines, in order, to the world's parameters ``data`` (in place); the
    final value of every drawn key goes into ``drawn`` (vectors as ``key[i]``)."""
    for line in lines:
        if envelope not in line.get("envelopes", ("indoor", "outdoor")):
            continue
        sec, _, name = line["key"].partition(".")
        value = data[sec][name]
        vector = isinstance(value, (list, tuple))
        nominal = np.asarray(value, dtype=float).reshape(-1)
        how = line["how"]
        if how == "horizontal":
            size = float(_draw(rng, line["dist"], 1)[0])
            azimuth = float(rng.uniform(0.0, 2.0 * math.pi))
            new = np.array([size * math.cos(azimuth), size * math.sin(azimuth), 0.0])
        else:
            x = _draw(rng, line["dist"], nominal.size if line.get("per_axis") else 1)
            new = {"scale": nominal * x, "set": np.broadcast_to(x, nominal.shape), "add": nominal + x}[how]
        data[sec][name] = [float(v) for v in new] if vector else float(new[0])
        if vector:
            for i, v in enumerate(new):
                drawn[f"{line['key']}[{i}]"] = float(v)
        else:
            drawn[line["key"]] = float(new[0])


def spread_seed(run_seed: int) -> int:
    """The seed of a throw's spread draw, from its simulation seed (distinct from its noise)."""
    return int(np.random.SeedSequence([run_seed, 2]).generate_state(1)[0])
