"""The golden-flight reference set: which throws are flown, and the record kept of each.

``THROWS`` lists about twenty throws, each drawn exactly as a campaign or
``quadrecover throw`` draws it: the scenario is ``world.scenario.throw_for_index(envelope,
master_seed, index)`` with the named faults added by ``world.faults.with_faults`` (what
``--faults`` does), the world's noise seed is ``sim.throw_seed(master_seed, index)``, and the
flight is ``sim.run_throw`` with ``vo``, ``controller``, ``duration``, ``record`` and the
config overrides (``--stage1-thrust X`` is the override ``control.thrust.stage1_thrust=X``).
Only these public entry points are used, so the set keeps flying across refactors of the
simulator's internals.

``record(throw)`` flies one throw and returns a JSON-safe dict: the inputs, outcome, failure
class, release time, stage entry times, lock time, every metric, every event, the textureless
patches, and for ``record=True`` throws the shape, columns and a sha256 of the recorded log.

Floats are kept exactly: Python's ``repr`` of a float64, which ``json`` writes, reads back
to the same bits. Non-finite floats are stored as the strings "nan", "inf" and "-inf"
(everywhere: metrics, times, events). ``first_difference`` compares two records with floats
bit for bit (so 0.0 and -0.0 differ).

The log hash: columns in sorted order; for each, its name (UTF-8) and a NUL byte, then its
values as little-endian float64 bytes, with every NaN written as the one canonical NaN (a NaN
is a NaN whatever its sign or payload bits; those depend on how it was produced).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
GOLDEN_JSON = HERE / "golden_flights.json"
FORMAT = 1

S1 = "control.thrust.stage1_thrust"  # the override ``--stage1-thrust`` sets


@dataclass(frozen=True)
class GoldenThrow:
    name: str
    envelope: str
    index: int
    master_seed: int = 0
    vo: str = "none"
    controller: str = "paper"
    faults: tuple[str, ...] = ()
    overrides: dict = field(default_factory=dict)
    duration: float = 10.0
    record: bool = False  # fly with record=True and keep a hash of the full log

    def inputs(self) -> dict[str, Any]:
        return {
            "envelope": self.envelope,
            "master_seed": self.master_seed,
            "index": self.index,
            "vo": self.vo,
            "controller": self.controller,
            "faults": list(self.faults),
            "overrides": dict(self.overrides),
            "duration": self.duration,
            "record": self.record,
        }


def _outdoor(i: int) -> GoldenThrow:
    # two of the twelve fly with the full log (the Python loop); the others take the
    # compiled free-flight loop (simloop.fly_free), which record=True switches off
    return GoldenThrow(f"outdoor_{i:02d}_vo_none", "outdoor", i, record=i in (3, 8))


THROWS: tuple[GoldenThrow, ...] = (
    # stages 1-3, the default stage-1 thrust ("brake"): all twelve recover
    *(_outdoor(i) for i in range(12)),
    # the other stage-1 thrust options: #5 crashes with tilt_shaped (and with paper) where
    # brake recovers; #0 recovers with the paper's c = g
    GoldenThrow("outdoor_05_stage1_tilt_shaped", "outdoor", 5, overrides={S1: "tilt_shaped"}),
    GoldenThrow("outdoor_00_stage1_paper", "outdoor", 0, overrides={S1: "paper"}),
    # the ArduPilot Throw-mode baseline: #0 never detects the throw before it lands,
    # #2 detects it, spools up, uprights and still hits the ground
    GoldenThrow("outdoor_00_ardupilot", "outdoor", 0, controller="ardupilot"),
    GoldenThrow("outdoor_02_ardupilot", "outdoor", 2, controller="ardupilot"),
    # own VO, all five stages. Vision throws are the slow ones, so they fly shorter: the lock
    # comes about 1.4 s after release and the hold window is 3 s, so 5 s is a full recovery
    GoldenThrow("indoor_02_vo_own", "indoor", 2, vo="own", duration=5.0),
    GoldenThrow("indoor_03_vo_own_recorded", "indoor", 3, vo="own", duration=5.0, record=True),
    # commanded flips at 2.5 s after release, inside the first hold window (lock at 1.4 s):
    # the flip (done ~0.83 s later) drops the stack back to stage 1, vision re-initialises,
    # and the vehicle re-locks; the pitch flip re-locks at 4.8 s and holds (recovered),
    # the roll flip re-locks at 6.0 s and the 8 s run ends inside its window (timeout,
    # relocked_hold_window_incomplete)
    GoldenThrow("indoor_02_vo_own_flip", "indoor", 2, vo="own", faults=("flip:2.5",), duration=8.0),
    GoldenThrow(
        "indoor_02_vo_own_pitch_flip", "indoor", 2, vo="own", faults=("pitch_flip:2.5",), duration=8.0
    ),
)
BY_NAME = {t.name: t for t in THROWS}
assert len(BY_NAME) == len(THROWS), "throw names must be unique"


# --- JSON-safe values -------------------------------------------------------------------


def jfloat(x) -> float | str:
    """A float as JSON keeps it exactly: the float itself, or "nan" / "inf" / "-inf"."""
    x = float(x)
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return x


def jvalue(v):
    """Any result value as JSON: floats (numpy ones too) via ``jfloat``, containers recursively."""
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return jfloat(v)
    if isinstance(v, str):
        return v
    if v is None:
        return None
    if isinstance(v, dict):
        return {str(k): jvalue(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [jvalue(x) for x in v]
    raise TypeError(f"no JSON form for {type(v).__name__}: {v!r}")


def log_digest(log) -> dict[str, Any]:
    """Shape, sorted column names and sha256 of a recorded log (see the module docstring)."""
    cols = sorted(str(c) for c in log.columns)
    h = hashlib.sha256()
    for c in cols:
        values = np.ascontiguousarray(log[c].to_numpy(dtype=np.float64), dtype="<f8").copy()
        values[np.isnan(values)] = np.nan
        h.update(c.encode() + b"\0")
        h.update(values.tobytes())
    return {"shape": [int(log.shape[0]), int(log.shape[1])], "columns": cols, "sha256": h.hexdigest()}


# --- flying -----------------------------------------------------------------------------


def fly(throw: GoldenThrow):
    """The ``sim.ThrowResult`` of one reference throw (drawn and flown as the CLI does)."""
    from quadrecover.sim import run_throw, throw_seed
    from quadrecover.world.scenario import throw_for_index

    scenario = throw_for_index(throw.envelope, throw.master_seed, throw.index)
    if throw.faults:
        from quadrecover.world.faults import with_faults

        scenario = with_faults(scenario, throw.faults)
    return run_throw(
        scenario,
        seed=throw_seed(throw.master_seed, throw.index),
        vo=throw.vo,
        controller=throw.controller,
        duration=throw.duration,
        record=throw.record,
        config_overrides=dict(throw.overrides) or None,
    )


def result_record(throw: GoldenThrow, result) -> dict[str, Any]:
    """The JSON-safe record of a flown throw."""
    from quadrecover.sim import throw_seed

    outcome = getattr(result.outcome, "value", result.outcome)
    rec: dict[str, Any] = {
        "name": throw.name,
        "inputs": throw.inputs(),
        "run_seed": int(throw_seed(throw.master_seed, throw.index)),
        "outcome": str(outcome),
        "failure_class": str(result.failure_class),
        "t_release": jfloat(result.t_release),
        "t_stage": {str(k): jfloat(v) for k, v in sorted(result.t_stage.items())},
        "t_lock": None if result.t_lock is None else jfloat(result.t_lock),
        "metrics": {str(k): jvalue(v) for k, v in sorted(result.metrics.items())},
        "events": [[jfloat(t), str(src), str(text)] for t, src, text in result.events],
        "textureless_patches": jvalue(result.patches),
    }
    if throw.record:
        rec["log"] = log_digest(result.log)
    return rec


def record(throw: GoldenThrow) -> dict[str, Any]:
    """Fly ``throw`` and return its record."""
    return result_record(throw, fly(throw))


def records(throws=THROWS, progress=None) -> dict[str, dict[str, Any]]:
    """name -> record of every throw; ``progress(throw, record, seconds)`` after each one."""
    import time

    out = {}
    for t in throws:
        start = time.perf_counter()
        out[t.name] = record(t)
        if progress is not None:
            progress(t, out[t.name], time.perf_counter() - start)
    return out


# --- the stored file --------------------------------------------------------------------


def document(recs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    return {
        "about": "golden flights of quadrecover: a refactor must leave this file identical; "
        "a behaviour change regenerates it (python tests/golden/regenerate.py) in the same commit",
        "format": FORMAT,
        "platform": platform(),
        "throws": recs,
    }


def platform() -> dict[str, str]:
    """What a flight's last bits depend on besides the code: the libraries' versions, their
    BLAS, and the CPU features numpy dispatches its SIMD loops by (AVX-512 and AVX2 builds of
    the same ufunc differ in the last bit). Flights are bit for bit only on the same platform."""
    import platform as pf

    import llvmlite
    import numba
    import scipy
    from numpy._core._multiarray_umath import __cpu_features__

    blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
    return {
        "python": pf.python_version(),
        "machine": pf.machine(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "numba": numba.__version__,
        "llvmlite": llvmlite.__version__,
        "blas": f"{blas.get('name')} {blas.get('version')}",
        "cpu_features": " ".join(sorted(k for k, on in __cpu_features__.items() if on)),
    }


# On another platform a flight is compared within these bounds. Measured between two machines
# (AVX-512 and AVX2, numpy 2.4): flights without vision differ by at most 2e-12 relative (the
# error sums); with vision the last-bit differences grow through feature detection and the VO
# to 2 ms in an event time and 1.7 % in a metric, with the same outcome and stage sequence.
REL_NO_VISION = 1e-9
REL_VISION = 0.05
DT_VISION = 0.01  # s, event and stage times
_NUMBER = re.compile(r"-?\d+(\.\d+)?")


def close_difference(stored, flown, vision: bool, path: str = "") -> tuple[str, Any, Any] | None:
    """``first_difference`` within the cross-platform bounds above, or None.

    Strings, outcomes and counts must be equal (event texts with their numbers masked, when
    the flight has vision), floats within ``REL_NO_VISION`` (``REL_VISION`` with vision; times
    then within ``DT_VISION`` s); a log is compared by shape and columns, not by its hash."""
    if isinstance(stored, dict) and isinstance(flown, dict):
        for k in sorted(set(stored) | set(flown)):
            p = f"{path}.{k}" if path else str(k)
            if k not in flown or k not in stored:
                return p, stored.get(k, "<missing>"), flown.get(k, "<missing>")
            if k == "sha256":
                continue
            d = close_difference(stored[k], flown[k], vision, p)
            if d is not None:
                return d
        return None
    if isinstance(stored, list) and isinstance(flown, list):
        if len(stored) != len(flown):
            return f"{path} (length)", len(stored), len(flown)
        for i, (a, b) in enumerate(zip(stored, flown)):
            d = close_difference(a, b, vision, f"{path}[{i}]")
            if d is not None:
                return d
        return None
    if isinstance(stored, float) and isinstance(flown, float):
        is_time = path.startswith(("events", "t_stage", "t_lock", "t_release"))
        if vision and is_time:
            ok = abs(stored - flown) <= DT_VISION
        else:
            rel = REL_VISION if vision else REL_NO_VISION
            ok = abs(stored - flown) <= max(rel * max(abs(stored), abs(flown)), 1e-12)
        return None if ok else (path, stored, flown)
    if vision and isinstance(stored, str) and isinstance(flown, str) and path.startswith("events"):
        return None if _NUMBER.sub("#", stored) == _NUMBER.sub("#", flown) else (path, stored, flown)
    if type(stored) is not type(flown):
        return path, stored, flown
    return None if stored == flown else (path, stored, flown)


def dumps(doc: dict[str, Any]) -> str:
    return json.dumps(doc, sort_keys=True, indent=1, allow_nan=False) + "\n"


def load(path: Path = GOLDEN_JSON) -> dict[str, Any]:
    return json.loads(Path(path).read_text())


def first_difference(stored, flown, path: str = "") -> tuple[str, Any, Any] | None:
    """(key path, stored value, flown value) of the first difference, or None if identical.

    Dict keys are compared in sorted order, lists item by item; floats bit for bit, and a
    float never equals an int or a string (a metric turned NaN shows as "nan" vs a number)."""
    if isinstance(stored, dict) and isinstance(flown, dict):
        for k in sorted(set(stored) | set(flown)):
            p = f"{path}.{k}" if path else str(k)
            if k not in flown:
                return p, stored[k], "<missing>"
            if k not in stored:
                return p, "<missing>", flown[k]
            d = first_difference(stored[k], flown[k], p)
            if d is not None:
                return d
        return None
    if isinstance(stored, list) and isinstance(flown, list):
        for i, (a, b) in enumerate(zip(stored, flown)):
            d = first_difference(a, b, f"{path}[{i}]")
            if d is not None:
                return d
        if len(stored) != len(flown):
            n = min(len(stored), len(flown))
            return (
                f"{path}[{n}]",
                stored[n] if n < len(stored) else "<missing>",
                flown[n] if n < len(flown) else "<missing>",
            )
        return None
    if type(stored) is not type(flown):
        return path, stored, flown
    if isinstance(stored, float):
        return None if stored.hex() == flown.hex() else (path, stored, flown)
    return None if stored == flown else (path, stored, flown)
