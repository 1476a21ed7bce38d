"""All controller parameters in one typed bundle, loaded from ``params/control.yaml``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ...config import PARAMS_DIR, ConfigError, from_mapping, load_yaml
from ..estimation.rotor_health import RotorHealthParams
from ..estimation.thrust_gain import ThrustGainParams
from .allocation import AllocationParams
from .attitude import AttitudeGains
from .position import AccelerationLimits, PositionGains
from .rates import RateGains
from .thrust import ThrustParams


@dataclass(frozen=True, slots=True)
class ControlParams:
    """Gains and limits of (8)–(21), the stage-1 thrust and the allocation saturation."""

    position: PositionGains  # (8)
    acceleration: AccelerationLimits  # bounds on a_des before (9)–(10)
    attitude: AttitudeGains  # (15), (20)
    rates: RateGains  # (21)
    thrust: ThrustParams  # c_des limit and stage-1 thrust
    thrust_adaptation: ThrustGainParams  # the thrust per command, learned in flight
    allocation: AllocationParams  # saturation of (6)–(7)
    rotor_failure: RotorHealthParams  # a stopped rotor, detected from the gyro

    def __post_init__(self) -> None:
        if self.acceleration.a_z_min >= self.thrust.c_max:
            raise ConfigError("acceleration.a_z_min must be below thrust.c_max")


CONTROL_YAML = PARAMS_DIR / "control.yaml"


def load_control_yaml(path: str | Path | None = None) -> dict:
    """The raw mapping of control.yaml (sections ``control`` and ``supervisor``)."""
    data = load_yaml(path or CONTROL_YAML)
    for section in ("control", "supervisor"):
        if section not in data:
            raise ConfigError(f"missing section {section!r} in {path or CONTROL_YAML}")
    return data


def load_control_params(path: str | Path | None = None) -> ControlParams:
    return from_mapping(ControlParams, load_control_yaml(path)["control"], "control")
