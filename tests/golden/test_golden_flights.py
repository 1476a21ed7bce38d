"""Golden flights: about twenty reference throws must fly exactly as recorded.

A refactor must leave this identical: every throw of ``flights.THROWS`` is flown again and
its record (outcome, failure class, release and stage times, every metric, every event,
and for three throws a sha256 of the full recorded log) must equal the one stored in
``golden_flights.json``, floats bit for bit on the platform the file was flown on (its
``platform``: library versions and CPU features); on another one within the bounds of
``flights.close_difference``, with a warning saying so.

A behaviour change regenerates the file in the same commit with
``python tests/golden/regenerate.py`` and says why in the commit message.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import flights  # noqa: E402


@pytest.fixture(scope="module")
def doc() -> dict:
    if not flights.GOLDEN_JSON.is_file():
        pytest.fail(f"{flights.GOLDEN_JSON} is missing: run python tests/golden/regenerate.py")
    doc = flights.load()
    assert doc.get("format") == flights.FORMAT, "golden_flights.json has another format: regenerate it"
    return doc


@pytest.fixture(scope="module")
def golden(doc) -> dict:
    return doc["throws"]


@pytest.fixture(scope="module")
def same_platform(doc) -> bool:
    """Bit for bit on the platform the file was flown on; elsewhere within flights' bounds."""
    here = flights.platform()
    if doc.get("platform") == here:
        return True
    stored = doc.get("platform") or {}
    differs = ", ".join(k for k in sorted(set(here) | set(stored)) if here.get(k) != stored.get(k))
    warnings.warn(
        f"golden flights were flown on another platform ({differs} differ): compared within "
        "flights.REL_NO_VISION / REL_VISION / DT_VISION, not bit for bit",
        stacklevel=1,
    )
    return False


def test_the_stored_set_is_the_defined_set(golden):
    assert sorted(golden) == sorted(flights.BY_NAME), (
        "golden_flights.json holds other throws than flights.THROWS: regenerate it"
    )


@pytest.mark.parametrize("throw", flights.THROWS, ids=[t.name for t in flights.THROWS])
def test_golden_flight(throw, golden, same_platform):
    if throw.name not in golden:
        pytest.fail(f"throw {throw.name} is not in golden_flights.json: regenerate it")
    flown = flights.record(throw)
    if same_platform:
        diff = flights.first_difference(golden[throw.name], flown)
    else:
        diff = flights.close_difference(golden[throw.name], flown, vision=throw.vo != "none")
    if diff is not None:
        import quadrecover

        key, stored, new = diff
        pytest.fail(
            f"golden flight {throw.name} differs at {key}: stored {stored!r}, flown {new!r}\n"
            f"  (stored outcome {golden[throw.name]['outcome']!r}, flown {flown['outcome']!r}; "
            f"quadrecover from {Path(quadrecover.__file__).parent})\n"
            "  A refactor must leave the golden flights identical; a behaviour change regenerates\n"
            "  them with python tests/golden/regenerate.py and says why in the commit message.",
            pytrace=False,
        )


def test_cross_platform_bounds_pass_rounding_and_catch_behaviour(golden):
    import copy

    plain = golden["outdoor_00_vo_none"]
    vision = golden["indoor_02_vo_own_flip"]
    assert flights.close_difference(plain, copy.deepcopy(plain), vision=False) is None

    def changed(rec, edit):
        rec = copy.deepcopy(rec)
        edit(rec)
        return rec

    m = "att_err_rms_deg"
    rounding = changed(plain, lambda r: r["metrics"].__setitem__(m, r["metrics"][m] * (1 + 3e-12)))
    assert flights.close_difference(plain, rounding, vision=False) is None
    behaviour = changed(plain, lambda r: r["metrics"].__setitem__(m, r["metrics"][m] * (1 + 1e-6)))
    assert flights.close_difference(plain, behaviour, vision=False)[0] == f"metrics.{m}"
    assert flights.close_difference(
        plain, changed(plain, lambda r: r.update(outcome="crashed")), vision=False
    )

    # with vision: an event 2 ms later with its last printed digit changed passes; 20 ms does not
    k = next(i for i, e in enumerate(vision["events"]) if "|v_xy|" in e[2])

    def later(dt, text):
        return lambda r: r["events"].__setitem__(k, [r["events"][k][0] + dt, r["events"][k][1], text])

    near = changed(vision, later(0.002, vision["events"][k][2][:-5] + "9 m/s"))
    assert flights.close_difference(vision, near, vision=True) is None
    assert flights.close_difference(vision, changed(vision, later(0.02, vision["events"][k][2])), vision=True)
    renamed = changed(vision, later(0.0, "HEIGHT <- 4 VELOCITY: |v_xy| 0.197 m/s"))
    assert flights.close_difference(vision, renamed, vision=True)
    fewer = changed(vision, lambda r: r["events"].pop())
    assert flights.close_difference(vision, fewer, vision=True)
