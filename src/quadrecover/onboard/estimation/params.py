"""Loading the estimator and launch-detector parameters from ``params/estimation.yaml``."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ...config import PARAMS_DIR, ConfigError, from_mapping, load_yaml, merge_overrides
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


def load_estimation_params(path: str | Path | None = None, overrides: dict | None = None) -> EstimationParams:
    """Read sections ``attitude``, ``height`` and ``launch``; a missing key is a ConfigError.
    ``overrides``: dotted keys over these sections (``--set``'s; others are ignored, so that a
    whole preset may be given)."""
    path = DEFAULT_PATH if path is None else Path(path)
    data = load_yaml(path)
    if overrides:
        mine = {
            k: v for k, v in overrides.items() if str(k).split(".")[0] in ("attitude", "height", "launch")
        }
        data = merge_overrides(data, mine)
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
