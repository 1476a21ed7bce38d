"""Golden flights: about twenty reference throws must fly exactly as recorded.

A refactor must leave this identical: every throw of ``flights.THROWS`` is flown again and
its record (outcome, failure class, release and stage times, every metric, every event,
and for three throws a sha256 of the full recorded log) must equal the one stored in
``golden_flights.json``, floats bit for bit.

A behaviour change regenerates the file in the same commit with
``python tests/golden/regenerate.py`` and says why in the commit message.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import flights  # noqa: E402


@pytest.fixture(scope="module")
def golden() -> dict:
    if not flights.GOLDEN_JSON.is_file():
        pytest.fail(f"{flights.GOLDEN_JSON} is missing: run python tests/golden/regenerate.py")
    doc = flights.load()
    assert doc.get("format") == flights.FORMAT, "golden_flights.json has another format: regenerate it"
    return doc["throws"]


def test_the_stored_set_is_the_defined_set(golden):
    assert sorted(golden) == sorted(flights.BY_NAME), (
        "golden_flights.json holds other throws than flights.THROWS: regenerate it"
    )


@pytest.mark.parametrize("throw", flights.THROWS, ids=[t.name for t in flights.THROWS])
def test_golden_flight(throw, golden):
    if throw.name not in golden:
        pytest.fail(f"throw {throw.name} is not in golden_flights.json: regenerate it")
    flown = flights.record(throw)
    diff = flights.first_difference(golden[throw.name], flown)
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
