"""Regenerate tests/golden/golden_flights.json on purpose: ``python tests/golden/regenerate.py``.

Run it only for a behaviour change, and commit the new file together with that change,
saying in the commit message why the golden flights changed. A refactor must not need it
(``test_golden_flights.py`` checks that the file is unchanged).

The file is flown with whichever ``quadrecover`` Python imports (printed first). To fly
another tree than the installed one, put its src first on the path, e.g.
``PYTHONPATH=../other-tree/src python tests/golden/regenerate.py`` (PYTHONPATH comes before the
editable install's path entry).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import flights  # noqa: E402


def main() -> int:
    import quadrecover

    print(f"quadrecover from {Path(quadrecover.__file__).parent}", flush=True)
    start = time.perf_counter()

    def progress(throw, rec, seconds):
        extra = f" log {rec['log']['shape']}" if "log" in rec else ""
        print(
            f"  {throw.name:34s} {rec['outcome']:9s} {rec['failure_class']:32s} {seconds:6.2f} s{extra}",
            flush=True,
        )

    recs = flights.records(progress=progress)
    text = flights.dumps(flights.document(recs))
    flights.GOLDEN_JSON.write_text(text)
    elapsed = time.perf_counter() - start
    print(
        f"wrote {flights.GOLDEN_JSON} ({len(recs)} throws, {len(text.encode()) / 1024:.1f} KiB) in {elapsed:.1f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
