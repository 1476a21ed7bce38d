"""Issue 20, stop when decided: a throw ends once its outcome can no longer change.

Under the success definition (sim's module docstring, the README) every judgement runs to the
end of the run: a hold won can be lost, and a ground contact at any time after release makes
any throw ``crashed``. So only a ground contact after release (once the scenario's last
scheduled change is past) ends a run early; NaN and exceptions ended runs before. A success is
never stopped. The outcome and failure class are those of the full run; the metrics of the
whole run (peaks, RMS errors, stages entered after the contact) are over the part flown.
"""

import dataclasses
import json
import math

import pandas as pd
import pytest

from quadrecover.campaign import CampaignSpec, load_results, run_campaign
from quadrecover.campaign.fake import FakeFlight
from quadrecover.campaign.spec import SPEC_FILE, read_spec
from quadrecover.cli.main import main
from quadrecover.config import ConfigError
from quadrecover.sim import Outcome, run_throw, throw_seed
from quadrecover.world.faults import last_scheduled, with_faults
from quadrecover.world.scenario import throw_for_index

TILT_SHAPED = {"control.thrust.stage1_thrust": "tilt_shaped"}  # outdoor #5 crashes with it (golden)

# the columns a stopped crash keeps from the full run: the judgement and what precedes the contact
JUDGED = [
    "outcome",
    "success",
    "failure_class",
    "t_release",
    "m_t_ground_contact",
    "m_height_release",
    "m_peak_acc_imu",
    "m_peak_acc_truth",
    "rel_height",
    "rel_speed",
    "phys_unrecoverable",
]


def _fly(index, *, vo="none", faults=(), overrides=None, duration=6.0, envelope="outdoor", stop):
    scenario = throw_for_index(envelope, 0, index)
    if faults:
        scenario = with_faults(scenario, faults)
    return run_throw(
        scenario,
        seed=throw_seed(0, index),
        vo=vo,
        duration=duration,
        config_overrides=overrides,
        stop_when_decided=stop,
    )


def _same(a, b) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))


def test_last_scheduled_is_the_last_change_a_fault_makes():
    assert last_scheduled(()) == 0.0
    assert last_scheduled(("range_sunlight", "wind", "link_delay")) == 0.0  # the same all run
    assert last_scheduled(("camera_blackout:3:0.5",)) == 3.5
    assert last_scheduled(("flip:2.5",)) == 3.5  # the flip's manoeuvre (faults.FLIP_TIME)
    assert last_scheduled(("motor_failure:1:4", "imu_spike:2")) == 4.0
    assert last_scheduled(("textureless_patch:5",)) == 5.0  # its command's send
    assert last_scheduled(("gust:3:0:2:1.5", "imu_dropout:1:0.1")) == 3.5


def test_a_crash_stops_at_the_contact_and_is_classified_as_the_full_run():
    full = _fly(5, overrides=TILT_SHAPED, stop=False)  # run_throw's default flies it all
    stop = _fly(5, overrides=TILT_SHAPED, stop=True)
    assert full.outcome is stop.outcome is Outcome.CRASHED
    assert full.failure_class == stop.failure_class == "ground_contact_stage2"
    assert full.flown == pytest.approx(6.0)
    t_touch = stop.metrics["t_ground_contact"]
    assert t_touch == full.metrics["t_ground_contact"]
    assert stop.flown == pytest.approx(t_touch, abs=0.01)  # stopped at the touch-down
    for k in ("height_release", "peak_acc_imu", "peak_acc_truth", "t_stage1", "t_stage2", "launch_latency"):
        assert _same(stop.metrics[k], full.metrics[k]), k


def test_a_later_motor_failure_or_flip_is_waited_for():
    """Not decided while the scenario still has a scheduled change: the rotor stopping at 3 s
    makes the full run's crash a motor_failure, so the stopped one must see it too."""
    full = _fly(5, overrides=TILT_SHAPED, faults=("motor_failure:0:3",), stop=False)
    stop = _fly(5, overrides=TILT_SHAPED, faults=("motor_failure:0:3",), stop=True)
    assert (full.outcome, full.failure_class) == (stop.outcome, stop.failure_class)
    assert stop.failure_class == "motor_failure"
    assert stop.metrics["t_ground_contact"] < 1.0  # crashed long before the rotor stopped
    assert 3.0 <= stop.flown < 3.1
    flip = _fly(5, overrides=TILT_SHAPED, faults=("flip:2.5",), stop=True)
    assert flip.outcome is Outcome.CRASHED and 3.5 <= flip.flown < 3.6  # flip sent at 2.5, over at 3.5


def test_vision_crash_stops_after_the_last_fault_and_a_success_flies_to_the_end():
    # full stack, a crash: stopped at the contact; with a blackout later, only after it
    blackout = ("camera_blackout:3:0.5",)  # 4 s runs: the blackout ends at 3.5 s
    full = _fly(5, vo="own", overrides=TILT_SHAPED, faults=blackout, duration=4.0, stop=False)
    late = _fly(5, vo="own", overrides=TILT_SHAPED, faults=blackout, duration=4.0, stop=True)
    early = _fly(5, vo="own", overrides=TILT_SHAPED, duration=4.0, stop=True)
    assert full.outcome is late.outcome is early.outcome is Outcome.CRASHED
    assert full.failure_class == late.failure_class == early.failure_class
    assert early.flown == pytest.approx(early.metrics["t_ground_contact"], abs=0.01)
    assert 3.5 <= late.flown < 3.6
    # a success is judged to the end ("held at the end"): never stopped, the same run exactly
    ok_full = _fly(2, vo="own", envelope="indoor", duration=5.0, stop=False)
    ok_stop = _fly(2, vo="own", envelope="indoor", duration=5.0, stop=True)
    assert ok_stop.outcome is ok_full.outcome is Outcome.RECOVERED
    assert ok_stop.flown == ok_full.flown == pytest.approx(5.0)
    assert ok_stop.metrics.keys() == ok_full.metrics.keys()
    assert all(_same(ok_stop.metrics[k], ok_full.metrics[k]) for k in ok_full.metrics)
    assert ok_stop.events == ok_full.events


@pytest.mark.slow
def test_200_outdoor_throws_give_the_same_outcomes_in_less_simulated_time(tmp_path):
    """200 outdoor throws without vision (6 s, the envelope at 1.5 for a few more crashes):
    every outcome and failure class as the full run; every throw not stopped exactly as flown
    in full; the stopped ones (crashes) fly less. Measured (seed 0): 7 of 200 crashed, stopped
    0.32-0.68 s after release, 1161.2 s flown instead of 1200.1 s (3 %); at scale 1 only 2 crash."""
    spec = CampaignSpec("outdoor", 200, 0, vo="none", duration=6.0, envelope_scale=1.5)
    run_campaign(spec, tmp_path / "stop", workers=2, progress=False)
    full_spec = dataclasses.replace(spec, stop_when_decided=False)
    run_campaign(full_spec, tmp_path / "full", workers=2, progress=False)
    stop, full = load_results(tmp_path / "stop"), load_results(tmp_path / "full")
    assert list(stop.idx) == list(full.idx) == list(range(200))
    assert (stop.stop_when_decided == 1).all() and (full.stop_when_decided == 0).all()
    assert (stop.outcome == full.outcome).all() and (stop.failure_class == full.failure_class).all()
    assert (full.flown_duration > 6.0 - 1e-6).all()
    stopped = stop.flown_duration < 6.0 - 1e-6
    assert (stop.outcome[stopped] == "crashed").all()
    # what a stopped crash keeps: its judgement and what came before the contact
    pd.testing.assert_frame_equal(stop.loc[stopped, JUDGED], full.loc[stopped, JUDGED])
    for i in stop.index[stopped]:
        at_touch = int(stop.failure_class[i].removeprefix("ground_contact_stage"))
        for k in range(1, at_touch + 1):  # the stages entered before the contact
            assert stop.at[i, f"dt_stage{k}"] == full.at[i, f"dt_stage{k}"], (i, k)
        assert stop.flown_duration[i] == pytest.approx(stop.m_t_ground_contact[i], abs=0.01)
    # the others are the same runs, column for column
    same = [c for c in full.columns if c not in ("wall_s", "cpu_s", "stop_when_decided")]
    pd.testing.assert_frame_equal(stop.loc[~stopped, same], full.loc[~stopped, same])
    assert stopped.sum() >= 3
    saved = full.flown_duration.sum() - stop.flown_duration.sum()
    assert saved > 25.0  # s of simulated time (measured 38.8 s)


def test_the_cli_records_full_duration_and_a_resume_keeps_it(tmp_path, capsys):
    out = tmp_path / "c"
    argv = ["campaign", "--throws", "1", "--vo", "none", "--duration", "1", "--workers", "1"]
    argv += ["--quiet", "--no-report", "--out", str(out)]
    assert main([*argv, "--full-duration"]) == 0
    assert read_spec(out).stop_when_decided is False
    df = load_results(out)
    assert list(df.stop_when_decided) == [0] and df.flown_duration.iloc[0] == pytest.approx(1.0, abs=1e-3)
    # a resume without the flag continues the campaign as it was flown
    resume = ["campaign", "--throws", "2", "--resume", "--workers", "1", "--quiet", "--no-report"]
    assert main([*resume, "--out", str(out)]) == 0
    assert list(load_results(out).stop_when_decided) == [0, 0]
    # a new campaign stops by default; a resume of it with --full-duration is refused
    out2 = tmp_path / "d"
    assert main([*argv[:-1], str(out2)]) == 0
    assert read_spec(out2).stop_when_decided is True
    assert list(load_results(out2).stop_when_decided) == [1]
    capsys.readouterr()
    assert main([*resume, "--out", str(out2), "--full-duration"]) == 2
    assert "stop_when_decided" in capsys.readouterr().err
    assert len(load_results(out2)) == 1


def test_a_spec_with_the_other_setting_is_another_campaign(tmp_path):
    spec = CampaignSpec("outdoor", 4, 3, vo="none")
    assert spec.stop_when_decided is True  # on by default in campaigns
    full = dataclasses.replace(spec, stop_when_decided=False)
    assert spec.same_campaign(full) == ["stop_when_decided"]
    assert CampaignSpec.from_json(full.to_json()) == full
    run_campaign(spec, tmp_path, fly=FakeFlight(spec), workers=1, progress=False)
    with pytest.raises(ConfigError, match="stop_when_decided"):
        run_campaign(full, tmp_path, fly=FakeFlight(full), workers=1, progress=False, resume=True)
    with pytest.raises(ConfigError, match="stop_when_decided"):
        CampaignSpec("outdoor", 4, 3, stop_when_decided="yes")


def test_a_campaign_json_from_before_flew_the_whole_duration(tmp_path):
    """campaign.json without the key: those throws flew the whole duration, so a resume takes
    that (the CLI) or refuses a stopping spec (never mixed), and the report's command says so."""
    from quadrecover.analysis.report import campaign_info

    spec = CampaignSpec("outdoor", 2, 3, vo="none")
    run_campaign(spec, tmp_path, fly=FakeFlight(spec), workers=1, progress=False)
    doc = json.loads((tmp_path / SPEC_FILE).read_text())
    del doc["spec"]["stop_when_decided"]
    (tmp_path / SPEC_FILE).write_text(json.dumps(doc))
    assert read_spec(tmp_path).stop_when_decided is False
    with pytest.raises(ConfigError, match="stop_when_decided"):
        run_campaign(spec, tmp_path, fly=FakeFlight(spec), workers=1, progress=False, resume=True)
    assert campaign_info(tmp_path)["command"].endswith(f"--full-duration --out {tmp_path}")
    new = dataclasses.replace(spec, throws=3)
    run_campaign(new, tmp_path / "y", fly=FakeFlight(new), workers=1, progress=False)
    assert "--full-duration" not in campaign_info(tmp_path / "y")["command"]
