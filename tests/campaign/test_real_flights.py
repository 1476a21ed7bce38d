"""Two real throws through the whole campaign path (sim.run_throw), kept short."""

import math

from quadrecover.campaign import load_results, load_scenario
from quadrecover.campaign.flight import result_columns
from quadrecover.cli.main import main
from quadrecover.sim import run_throw


def test_campaign_verb_flies_real_throws_and_replays_one(tmp_path, capsys):
    out = tmp_path / "c"
    argv = [
        "campaign",
        "--envelope",
        "outdoor",
        "--throws",
        "2",
        "--seed",
        "0",
        "--vo",
        "none",
        "--duration",
        "2",
        "--workers",
        "1",
        "--quiet",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    assert "2 throws stored" in capsys.readouterr().out
    df = load_results(out)
    assert list(df["idx"]) == [0, 1]
    assert set(df["outcome"]) <= {"recovered", "crashed", "timeout", "diverged", "nan", "error"}
    assert (df["error"] == "").all()
    for col in (
        "sc_release_height",
        "rel_rate_dps",
        "m_height_lost",
        "m_peak_acc_imu",
        "m_peak_rate_truth",
        "bound_t_level",
        "phys_unrecoverable",
    ):
        assert df[col].notna().all(), col
    assert (out / "report.html").is_file()
    # throw 1 flown again from the campaign directory gives the stored row
    scenario, settings = load_scenario(out, 1)
    again = result_columns(run_throw(scenario, **settings))
    stored = df.iloc[1]
    for key, value in again.items():
        if isinstance(value, float) and math.isnan(value):
            assert math.isnan(stored[key]), key
        else:
            assert stored[key] == value, key
