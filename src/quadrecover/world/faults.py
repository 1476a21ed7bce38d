"""Named faults a throw can carry (``ThrowScenario.faults``), and what they do to the world.

A fault is a string ``name`` or ``name:arg:arg`` (times in s after release), so that a
campaign can name it on the command line (``--faults camera_blackout``) and a store can keep
it as text:

``camera_blackout[:start:duration]``
    the camera delivers black frames from ``start`` to ``start + duration`` after release
    (default 4.0 s and 0.5 s: after the paper's 2–3 s to position lock; issue 4's 0.5 s).
``camera_gain_ramp[:start:duration:gain]``
    a dark-to-bright transition (the paper names it): image gain ramps from 1 to ``gain``
    (default 4.0 s, 0.3 s, 3.0).
``range_sunlight[:outlier_prob:dropout_prob]``
    sunlight disturbing the TeraRanger (the paper's outdoor failures, Sec. IV-C): each range
    sample is an outlier (uniform over the range) or missing with these probabilities
    (default 0.05 and 0.2; assumption, the paper gives no rate).
"""

from __future__ import annotations

import dataclasses

from ..config import ConfigError

FAULTS = {
    "camera_blackout": (4.0, 0.5),
    "camera_gain_ramp": (4.0, 0.3, 3.0),
    "range_sunlight": (0.05, 0.2),
}


def parse_fault(text: str) -> tuple[str, tuple[float, ...]]:
    """("name", args) of a fault string, with the defaults filled in."""
    name, *args = str(text).split(":")
    if name not in FAULTS:
        raise ConfigError(f"unknown fault {name!r}; known: {', '.join(sorted(FAULTS))}")
    defaults = FAULTS[name]
    if len(args) > len(defaults):
        raise ConfigError(f"fault {text!r}: at most {len(defaults)} arguments")
    try:
        values = tuple(float(a) for a in args) + defaults[len(args):]
    except ValueError:
        raise ConfigError(f"fault {text!r}: arguments must be numbers") from None
    if any(v < 0 for v in values):
        raise ConfigError(f"fault {text!r}: arguments must be >= 0")
    return name, values


def with_faults(scenario, faults) -> object:
    """``scenario`` with ``faults`` added (checked now, so a bad name fails before flying)."""
    for f in faults:
        parse_fault(f)
    return dataclasses.replace(scenario, faults=tuple(scenario.faults) + tuple(str(f) for f in faults))


def camera_faults(scenario, base):
    """The camera's ``CameraFaults`` for this throw: ``base`` plus the scenario's camera faults."""
    t_release = float(scenario.t_release)
    out = base
    for f in getattr(scenario, "faults", ()):
        name, v = parse_fault(f)
        if name == "camera_blackout":
            out = dataclasses.replace(out, blackout=(t_release + v[0], t_release + v[0] + v[1]))
        elif name == "camera_gain_ramp":
            out = dataclasses.replace(out, gain_ramp=(t_release + v[0], t_release + v[0] + v[1], 1.0, v[2]))
    return out


def rangefinder_params(scenario, base):
    """The range sensor's parameters for this throw: ``base`` with the scenario's range faults."""
    out = base
    for f in getattr(scenario, "faults", ()):
        name, v = parse_fault(f)
        if name == "range_sunlight":
            out = dataclasses.replace(out, outlier_prob=min(1.0, v[0]), dropout_prob=min(1.0, v[1]))
    return out
