"""Resume: a campaign stopped part way and resumed stores exactly what an uninterrupted one does."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from quadrecover.campaign import CampaignSpec, load_results, run_campaign, store_frames_equal
from quadrecover.campaign.fake import FakeFlight
from quadrecover.campaign.store import STORE_FILE, ResultStore
from quadrecover.config import ConfigError

SPEC = CampaignSpec(envelope="outdoor", throws=30, seed=11)


def uninterrupted(tmp_path, spec=SPEC):
    out = tmp_path / "full"
    run_campaign(spec, out, fly=FakeFlight(spec), workers=1, progress=False)
    return load_results(out)


def test_resume_after_keyboard_interrupt_equals_uninterrupted(tmp_path):
    out = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        run_campaign(SPEC, out, fly=FakeFlight(SPEC, interrupt_at=13), workers=1, progress=False)
    partial = load_results(out)
    assert list(partial["idx"]) == list(range(13))  # every throw before the interrupt is kept
    run = run_campaign(SPEC, out, fly=FakeFlight(SPEC), workers=1, resume=True, progress=False)
    assert run.flown == SPEC.throws - 13  # nothing flown twice
    assert store_frames_equal(load_results(out), uninterrupted(tmp_path))


def test_resume_after_interrupt_with_worker_processes(tmp_path):
    out = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        # the interrupt is raised inside a worker and re-raised here when its result is read
        run_campaign(SPEC, out, fly=FakeFlight(SPEC, interrupt_at=20), workers=2, progress=False)
    kept = len(load_results(out))
    assert 0 < kept < SPEC.throws
    run_campaign(SPEC, out, fly=FakeFlight(SPEC), workers=2, resume=True, progress=False)
    assert store_frames_equal(load_results(out), uninterrupted(tmp_path))


def test_resume_after_sigkill_equals_uninterrupted(tmp_path):
    out = tmp_path / "killed"
    script = textwrap.dedent(
        f"""
        from quadrecover.campaign import CampaignSpec, run_campaign
        from quadrecover.campaign.fake import FakeFlight
        spec = CampaignSpec(envelope="outdoor", throws=30, seed=11)
        run_campaign(spec, {str(out)!r}, fly=FakeFlight(spec, delay=0.05), workers=1, progress=False)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], start_new_session=True)
    try:
        deadline = time.time() + 60
        while time.time() < deadline:
            if (out / STORE_FILE).is_file():
                with ResultStore.in_dir(out) as store:
                    if store.count() >= 8:
                        break
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    kept = len(load_results(out))
    assert 8 <= kept < SPEC.throws
    run_campaign(SPEC, out, fly=FakeFlight(SPEC), workers=1, resume=True, progress=False)
    assert store_frames_equal(load_results(out), uninterrupted(tmp_path))


def test_resume_refuses_a_different_campaign(tmp_path):
    out = tmp_path / "c"
    run_campaign(SPEC, out, fly=FakeFlight(SPEC), workers=1, progress=False)
    other = CampaignSpec(envelope="outdoor", throws=30, seed=12)
    with pytest.raises(ConfigError, match="seed"):
        run_campaign(other, out, fly=FakeFlight(other), workers=1, resume=True, progress=False)


def test_existing_campaign_needs_resume(tmp_path):
    out = tmp_path / "c"
    run_campaign(SPEC, out, fly=FakeFlight(SPEC), workers=1, progress=False)
    with pytest.raises(ConfigError, match="--resume"):
        run_campaign(SPEC, out, fly=FakeFlight(SPEC), workers=1, progress=False)


def test_campaign_grows_and_throw_i_stays_throw_i(tmp_path):
    small = CampaignSpec(envelope="outdoor", throws=12, seed=11)
    out = tmp_path / "grow"
    run_campaign(small, out, fly=FakeFlight(small), workers=1, progress=False)
    run_campaign(SPEC, out, fly=FakeFlight(SPEC), workers=1, resume=True, progress=False)
    assert store_frames_equal(load_results(out), uninterrupted(tmp_path))


def test_resume_of_a_finished_campaign_flies_nothing(tmp_path):
    out = tmp_path / "c"
    run_campaign(SPEC, out, fly=FakeFlight(SPEC), workers=1, progress=False)
    run = run_campaign(SPEC, out, fly=FakeFlight(SPEC), workers=1, resume=True, progress=False)
    assert run.flown == 0 and run.stored == SPEC.throws


def test_flight_exception_becomes_error_row_and_campaign_goes_on(tmp_path):
    out = tmp_path / "c"
    run = run_campaign(SPEC, out, fly=FakeFlight(SPEC, raise_at=4), workers=1, progress=False)
    df = load_results(out)
    assert run.stored == SPEC.throws
    row = df[df["idx"] == 4].iloc[0]
    assert row["outcome"] == "error" and row["success"] == 0
    assert "fake failure at throw 4" in row["error"]


def test_resume_verb_takes_unspecified_options_from_campaign_json(tmp_path):
    import argparse

    from quadrecover.cli.campaign import _spec_from_args
    from quadrecover.cli.main import UserError

    stored = CampaignSpec(
        envelope="indoor", throws=40, seed=3, vo="none", controller="ardupilot", duration=5.0
    )
    args = argparse.Namespace(
        envelope=None,
        throws=None,
        seed=None,
        vo=None,
        controller=None,
        faults=None,
        duration=None,
        overrides=None,
        world_overrides=None,
        vehicle_spread=None,
        envelope_scale=None,
        binning=None,
    )
    assert _spec_from_args(args, stored) == stored
    args.throws = 80
    assert _spec_from_args(args, stored).throws == 80
    fresh = _spec_from_args(
        argparse.Namespace(
            envelope=None,
            throws=5,
            seed=None,
            vo=None,
            controller=None,
            faults=None,
            duration=None,
            overrides=None,
            world_overrides=None,
            vehicle_spread=None,
            envelope_scale=None,
            binning=None,
        ),
        None,
    )
    assert (fresh.envelope, fresh.seed, fresh.vo, fresh.controller, fresh.duration) == (
        "outdoor",
        0,
        "own",
        "paper",
        10.0,
    )
    assert fresh.config_overrides == {}
    varied = _spec_from_args(
        argparse.Namespace(
            envelope=None,
            throws=5,
            seed=None,
            vo="none",
            controller=None,
            faults=None,
            duration=None,
            overrides=["control.thrust.stage1_thrust=paper"],
            world_overrides=["vehicle.mass=0.5"],
            vehicle_spread="realistic",
            envelope_scale=None,
            binning=None,
        ),
        None,
    )
    assert varied.config_overrides == {"control.thrust.stage1_thrust": "paper"}
    assert (varied.world_overrides, varied.vehicle_spread) == ({"vehicle.mass": 0.5}, "realistic")
    bad = argparse.Namespace(**{**vars(args), "world_overrides": ["vehicle.mas=0.5"]})
    with pytest.raises(UserError, match="vehicle.mas"):
        _spec_from_args(bad, None)
    assert (
        _spec_from_args(argparse.Namespace(**{**vars(args), "throws": None}), varied) == varied
    )  # kept on resume
    binned = _spec_from_args(argparse.Namespace(**{**vars(args), "binning": 2}), None)
    assert binned.binning == 2 and _spec_from_args(args, binned).binning == 2  # kept on resume


def test_retry_errors_flies_the_broken_throws_again(tmp_path):
    out = tmp_path / "c"
    run_campaign(SPEC, out, fly=FakeFlight(SPEC, raise_at=4), workers=1, progress=False)
    run = run_campaign(
        SPEC, out, fly=FakeFlight(SPEC), workers=1, resume=True, retry_errors=True, progress=False
    )
    assert run.flown == 1
    assert store_frames_equal(load_results(out), uninterrupted(tmp_path))
