"""What a campaign is: its parameters, the seeds it derives, and its ``campaign.json``.

A campaign is fully described by a ``CampaignSpec``: envelope, number of throws, master
seed, visual odometry, controller, faults, flight duration, whether a throw stops when its
outcome is decided, and config overrides. Throw i
always gets the same scenario (``throw_for_index(envelope, seed, i)``, which draws from
``default_rng([seed, i])``) and the same simulation seed (``run_seed(seed, i)``), whatever
the number of throws, the executor or the order in which throws finish.

``campaign.json`` in the campaign directory holds the spec and the software versions; a
``--resume`` refuses to continue a campaign whose spec differs (apart from the number of
throws, which may grow) or whose quadrecover version differs: so throws stopped when decided
and throws flown for the whole duration (``--full-duration``) are never mixed in one store.
"""

from __future__ import annotations

import dataclasses
import json
import math
import platform
import subprocess
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from .. import __version__
from ..config import ConfigError, check_binning

ENVELOPES = ("indoor", "outdoor")
VOS = ("none", "own", "svo")
CONTROLLERS = ("paper", "ardupilot")
LINKS = ("inprocess", "mavlink")
SPEC_FILE = "campaign.json"
MAX_DURATION = 600.0  # s, longest throw a campaign flies (a bound, so that none runs forever)


@dataclass(frozen=True, slots=True)
class CampaignSpec:
    envelope: str  # "indoor" | "outdoor": the paper's throw envelopes (world sampler)
    throws: int  # number of throws, indices 0 … throws − 1
    seed: int  # master seed
    vo: str = "own"  # visual odometry: "own" | "svo" | "none" (stages 1–3 only)
    controller: str = "paper"  # "paper" (the five stages) | "ardupilot" (Throw-mode baseline)
    faults: tuple[str, ...] = ()  # fault names (world scenario faults), applied to every throw
    duration: float = 10.0  # s, simulated time after the start of each throw
    config_overrides: dict = field(default_factory=dict)  # the stack's belief: passed to run_throw unchanged
    world_overrides: dict = field(default_factory=dict)  # the world's truth: --world-set (world.spec)
    vehicle_spread: str = "none"  # "none" | "realistic": a true world drawn per throw (params/spread.yaml)
    envelope_scale: float = 1.0  # the envelope's push acceleration, body rate and speed times this
    # end each throw once its outcome is fixed (sim.run_throw's stop_when_decided: the same
    # outcomes, metrics over the flown part); False: fly the whole duration (--full-duration).
    # A campaign.json written before this field existed flew the whole duration (from_json)
    stop_when_decided: bool = True
    # the camera's on-sensor binning on both sides, world and stack (sim.run_throw's binning);
    # None: camera.yaml's and vision.yaml's
    binning: int | None = None
    # "mavlink": each throw's stack is a companion process (``quadrecover onboard``) talking to
    # the simulated vehicle over MAVLink on 127.0.0.1 (bridge/), in lock-step unless
    # ``link_realtime``; the stack then flies ``stack.output: rates_thrust``, which
    # ``config_overrides`` must say (the CLI adds it), so that the same spec flies in process
    link: str = "inprocess"
    link_realtime: bool = False

    def __post_init__(self) -> None:
        if self.envelope not in ENVELOPES:
            raise ConfigError(f"envelope must be one of {ENVELOPES}, got {self.envelope!r}")
        if self.vo not in VOS:
            raise ConfigError(f"vo must be one of {VOS}, got {self.vo!r}")
        if self.controller not in CONTROLLERS:
            raise ConfigError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        if isinstance(self.throws, bool) or not isinstance(self.throws, int) or self.throws < 0:
            raise ConfigError(f"throws must be a non-negative integer, got {self.throws!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed < 2**63:
            raise ConfigError(f"seed must be an integer in [0, 2^63), got {self.seed!r}")
        if not 0.0 < self.duration <= MAX_DURATION:
            raise ConfigError(f"duration must be in (0, {MAX_DURATION:g}] s, got {self.duration!r}")
        from ..world.faults import parse_fault

        for f in self.faults:  # a bad fault fails here, before any throw is flown
            parse_fault(f)
        from ..world.spec import SPREADS

        if self.vehicle_spread not in SPREADS:
            raise ConfigError(f"vehicle_spread must be one of {SPREADS}, got {self.vehicle_spread!r}")
        scale = self.envelope_scale
        if isinstance(scale, bool) or not isinstance(scale, int | float) or not (0.0 < scale < math.inf):
            raise ConfigError(f"envelope_scale must be a finite number > 0, got {scale!r}")
        object.__setattr__(self, "envelope_scale", float(scale))
        if not isinstance(self.stop_when_decided, bool | np.bool_):
            raise ConfigError(f"stop_when_decided must be true or false, got {self.stop_when_decided!r}")
        object.__setattr__(self, "stop_when_decided", bool(self.stop_when_decided))
        object.__setattr__(self, "faults", tuple(self.faults))
        if self.binning is not None:
            check_binning("binning", self.binning)
        if self.link not in LINKS:
            raise ConfigError(f"link must be one of {LINKS}, got {self.link!r}")
        if not isinstance(self.link_realtime, bool | np.bool_):
            raise ConfigError(f"link_realtime must be true or false, got {self.link_realtime!r}")
        object.__setattr__(self, "link_realtime", bool(self.link_realtime))
        if self.link == "mavlink":
            if self.controller != "paper":
                raise ConfigError("link mavlink flies the paper's stack (controller paper)")
            if self.config_overrides.get("stack.output") != "rates_thrust":
                raise ConfigError(
                    "link mavlink carries rates and thrust: config_overrides needs stack.output: rates_thrust"
                )
        elif self.link_realtime:
            raise ConfigError("link_realtime needs link mavlink")

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        d["faults"] = list(self.faults)
        return d

    @staticmethod
    def from_json(d: dict) -> CampaignSpec:
        known = {f.name for f in dataclasses.fields(CampaignSpec)}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"campaign.json: unknown spec key(s) {sorted(unknown)}")
        # before stop_when_decided existed every campaign flew the whole duration
        return CampaignSpec(**{"stop_when_decided": False, **d, "faults": tuple(d.get("faults", ()))})

    def same_campaign(self, other: CampaignSpec) -> list[str]:
        """Fields (other than `throws`) that differ: a resume needs an empty list."""
        return [
            f.name
            for f in dataclasses.fields(self)
            if f.name != "throws" and getattr(self, f.name) != getattr(other, f.name)
        ]


def run_seed(master_seed: int, index: int) -> int:
    """Simulation (sensor-noise) seed of throw `index`: the one ``quadrecover throw`` uses too."""
    from ..sim import throw_seed

    return throw_seed(master_seed, index)


def _git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True, text=True, timeout=5
        )
        return out.stdout.strip() if out.returncode == 0 else ""
    except (OSError, subprocess.SubprocessError):
        return ""


def versions() -> dict[str, str]:
    """The code a campaign is flown with: the package, its git commit and the libraries whose
    numbers reach the results (a ``--resume`` compares them all)."""
    import numba
    import pandas
    import scipy

    return {
        "quadrecover": __version__,
        "git": _git_commit(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "scipy": scipy.__version__,
        "pandas": pandas.__version__,
    }


def write_spec(out_dir: Path, spec: CampaignSpec) -> None:
    """Write ``campaign.json``: a new campaign's, or a grown one's new spec (the code it was
    created with and any recorded code change are kept)."""
    path = Path(out_dir) / SPEC_FILE
    if path.is_file():
        doc = {**read_campaign_json(out_dir), "spec": spec.to_json()}
    else:
        doc = {
            "spec": spec.to_json(),
            "versions": versions(),
            "created": datetime.now(UTC).isoformat(timespec="seconds"),
        }
    _write_doc(out_dir, doc)


def record_code_change(out_dir: Path, doc: dict, now: dict) -> None:
    """A ``--resume --allow-code-change``: the code it resumed with, kept in ``campaign.json``."""
    changes = list(doc.get("code_changes", []))
    changes.append({"at": datetime.now(UTC).isoformat(timespec="seconds"), "versions": now})
    _write_doc(out_dir, {**doc, "code_changes": changes})


def _write_doc(out_dir: Path, doc: dict) -> None:
    tmp = Path(out_dir) / (SPEC_FILE + ".tmp")
    tmp.write_text(json.dumps(doc, indent=2, sort_keys=True, allow_nan=False) + "\n")
    tmp.replace(Path(out_dir) / SPEC_FILE)


def read_campaign_json(out_dir: str | Path) -> dict:
    path = Path(out_dir) / SPEC_FILE
    if not path.is_file():
        raise FileNotFoundError(f"no {SPEC_FILE} in {out_dir} (not a campaign directory)")
    try:
        doc = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("spec"), dict):
        raise ConfigError(f"{path}: no 'spec' object (not a campaign.json)")
    return doc


def read_spec(out_dir: str | Path) -> CampaignSpec:
    return CampaignSpec.from_json(read_campaign_json(out_dir)["spec"])
