"""Loading the estimator and launch-detector parameters from ``params/estimation.yaml``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ...config import PARAMS_DIR, ConfigError, from_mapping, load_yaml
from ..recovery.launch import LaunchParams
from .attitude import AttitudeParams
from .height import HeightParams

DEFAULT_PATH = PARAMS_DIR / "estimation.yaml"


@dataclass(frozen=True, slots=True)
class EstimationParams:
    attitude: AttitudeParams
    height: HeightParams
    launch: LaunchParams

    def __iter__(self):  # allows `att, height, launch = load_estimation_params()`
        return iter((self.attitude, self.height, self.launch))


def load_estimation_params(path: str | Path | None = None) -> EstimationParams:
    """Read sections ``attitude``, ``height`` and ``launch``; a missing key is a ConfigError."""
    path = DEFAULT_PATH if path is None else Path(path)
    data = load_yaml(path)
    unknown = set(data) - {"attitude", "height", "launch"}
    if unknown:
        raise ConfigError(f"{path}: unknown section(s): {', '.join(sorted(unknown))}")
    for section in ("attitude", "height", "launch"):
        if not isinstance(data.get(section), dict):
            raise ConfigError(f"{path}: missing section {section}")
    return EstimationParams(
        attitude=from_mapping(AttitudeParams, data["attitude"], "attitude"),
        height=from_mapping(HeightParams, data["height"], "height"),
        launch=from_mapping(LaunchParams, data["launch"], "launch"),
    )
