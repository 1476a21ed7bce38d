"""A throw's log and summary against their dictionary in docs/OUTPUTS.md (issue 19, Logs):
every column and key documented, no documented column that no log has, typed Parquet beside
the CSV, and the raw sensor samples in the log equal to log.mcap's."""

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from quadrecover.cli.main import main

OUTPUTS = Path(__file__).resolve().parents[1] / "docs" / "OUTPUTS.md"


def documented(section: str) -> set[str]:
    """The names in the first cell of each table row of the docs section ``## <section>...``."""
    text = OUTPUTS.read_text()
    start = text.index(f"## {section}")
    end = text.find("\n## ", start + 1)
    names = set()
    for line in text[start : end if end > 0 else None].splitlines():
        if line.startswith("| `"):
            first = line.split("|")[1]
            for span in re.findall(r"`([^`]+)`", first):
                names.update(span.split())
    return names


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A short --vo none throw through the CLI."""
    d = tmp_path_factory.mktemp("throw")
    assert main(["throw", "--vo", "none", "--duration", "0.6", "--out", str(d)]) == 0
    return d


def ardupilot_log():
    """The ArduPilot baseline's log as `throw --controller ardupilot` records it (its telemetry
    has keys of its own)."""
    from quadrecover.sim import Recording, run_throw, throw_seed
    from quadrecover.world.scenario import throw_for_index

    recording = Recording(frame_every=0)
    r = run_throw(
        throw_for_index("outdoor", 0, 0),
        seed=throw_seed(0, 0),
        controller="ardupilot",
        duration=0.3,
        record=True,
        recording=recording,
    )
    return r.log


def test_every_log_column_is_in_the_dictionary_and_every_entry_in_a_log(run):
    names = documented("`log.csv` and `log.parquet`")
    seen = set()
    for what, log in (("paper", pd.read_parquet(run / "log.parquet")), ("ardupilot", ardupilot_log())):
        columns = set(log.columns)
        assert columns <= names, f"{what}: not in docs/OUTPUTS.md: {sorted(columns - names)}"
        seen |= columns
    assert names <= seen, f"documented but in no log: {sorted(names - seen)}"


def test_log_parquet_is_log_csv_with_integer_codes(run):
    d = run
    pq, csv = pd.read_parquet(d / "log.parquet"), pd.read_csv(d / "log.csv")
    assert {c: str(pq[c].dtype) for c in ("phase", "contact", "est_stage")} == dict.fromkeys(
        ("phase", "contact", "est_stage"), "int8"
    )
    assert (pq.drop(columns=["phase", "contact", "est_stage"]).dtypes == np.float64).all()
    assert set(pq["phase"]) == {0, 1, 2} and pq["est_stage"].max() == 3
    pd.testing.assert_frame_equal(pq, csv, check_dtype=False)


def test_the_logs_raw_imu_samples_are_log_mcaps(run):
    from quadrecover.analysis.mcap_log import read_topic

    d = run
    log = pd.read_parquet(d / "log.parquet")
    rows = read_topic(d / "log.mcap", "/imu")
    got = log[["imu_gx", "imu_gy", "imu_gz", "imu_ax", "imu_ay", "imu_az"]].to_numpy()
    want = [
        [m["angular_velocity"][k] for k in "xyz"] + [m["linear_acceleration"][k] for k in "xyz"]
        for _, m in rows
    ]
    np.testing.assert_array_equal(got, np.array(want))
    assert [tn for tn, _ in rows] == [round(t * 1e9) for t in log["imu_t"]]
    # the newest range sample at each row: at most one range period old, never from the future
    age = (log["t"] - log["range_t"]).dropna()
    assert len(age) > 0.9 * len(log) and age.between(-1e-12, 0.005 + 1e-9).all()


def test_a_dropped_imu_sample_is_nan_in_the_log():
    from quadrecover.sim import Recording, run_throw, throw_seed
    from quadrecover.world.faults import with_faults
    from quadrecover.world.scenario import throw_for_index

    scenario = with_faults(throw_for_index("outdoor", 0, 0), ["imu_dropout:0.05:0.02"])  # 10 samples
    recording = Recording(frame_every=0)
    r = run_throw(scenario, seed=throw_seed(0, 0), duration=0.2, record=True, recording=recording)
    dropped = r.log["imu_t"].isna()
    assert dropped.sum() == 10 and r.log.loc[dropped, "imu_gx"].isna().all()
    assert len(recording.imu) == len(r.log) - 10
    t_rel = r.log.loc[dropped, "t"] - r.t_release
    assert t_rel.min() >= 0.05 - 1e-9 and t_rel.max() < 0.07


def _keys(summary: dict) -> set[str]:
    keys = set()
    for k, v in summary.items():
        if k in ("metrics", "scenario", "settings", "world"):
            keys |= {f"{k}.{sub}" for sub in v}
        else:
            keys.add(k)
    return keys


def test_every_summary_key_is_documented(run):
    names = documented("`summary.json`")
    keys = _keys(json.loads((run / "summary.json").read_text()))
    assert "world.vehicle_mass_kg" in keys and keys <= names, f"not in docs: {sorted(keys - names)}"


def test_summary_settings_speak_the_clis_words(run):
    s = json.loads((run / "summary.json").read_text())["settings"]
    from quadrecover.sim import throw_seed

    assert (s["envelope"], s["seed"], s["index"]) == ("outdoor", 0, 0)
    assert s["run_seed"] == throw_seed(0, 0) and not math.isnan(s["duration"])
