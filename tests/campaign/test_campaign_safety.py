"""A campaign folder has one writer, one code, a complete store file, and no orphan workers
(issue 17, items 6-8)."""

import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time

import pytest

from quadrecover.campaign import CampaignSpec, load_results, run_campaign
from quadrecover.campaign.fake import FakeFlight
from quadrecover.campaign.runner import LOCK_FILE, CampaignLock
from quadrecover.campaign.spec import SPEC_FILE
from quadrecover.campaign.store import STORE_FILE
from quadrecover.config import ConfigError

SPEC = CampaignSpec(envelope="outdoor", throws=6, seed=5)


def test_a_second_writer_is_refused_with_who_holds_the_folder(tmp_path):
    out = tmp_path / "c"
    out.mkdir()
    with CampaignLock(out):
        with pytest.raises(ConfigError, match=f"in use by pid {os.getpid()}"):
            run_campaign(SPEC, out, fly=FakeFlight(SPEC), progress=False)
        assert not (out / SPEC_FILE).exists()  # refused before anything was written
    run = run_campaign(SPEC, out, fly=FakeFlight(SPEC), progress=False)  # released: now it flies
    assert run.stored == SPEC.throws and not (out / LOCK_FILE).exists()


def test_a_lock_left_by_a_dead_process_is_taken_over(tmp_path):
    out = tmp_path / "c"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait(timeout=30)
    import socket

    (out / LOCK_FILE).write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname(), "started": "x"}))
    run = run_campaign(SPEC, out, fly=FakeFlight(SPEC), progress=False)
    assert run.stored == SPEC.throws


def test_two_campaigns_on_one_folder_cannot_mix(tmp_path):
    """The issue's case: seeds 5 and 7 on one --out left campaign.json saying 5 over rows of 7."""
    out = tmp_path / "c"
    run_campaign(SPEC, out, fly=FakeFlight(SPEC), progress=False)
    other = CampaignSpec(envelope="outdoor", throws=6, seed=7)
    with pytest.raises(ConfigError, match="already holds a campaign"):
        run_campaign(other, out, fly=FakeFlight(other), progress=False)
    assert json.loads((out / SPEC_FILE).read_text())["spec"]["seed"] == 5


def test_resume_refuses_other_code_unless_allowed_and_then_records_it(tmp_path):
    out = tmp_path / "c"
    grown = CampaignSpec(envelope="outdoor", throws=10, seed=5)
    run_campaign(SPEC, out, fly=FakeFlight(SPEC), progress=False)
    doc = json.loads((out / SPEC_FILE).read_text())
    doc["versions"]["git"] = "0" * 40  # flown with another commit
    (out / SPEC_FILE).write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="git"):
        run_campaign(grown, out, fly=FakeFlight(grown), resume=True, progress=False)
    run = run_campaign(grown, out, fly=FakeFlight(grown), resume=True, progress=False, allow_code_change=True)
    assert run.flown == 4
    doc = json.loads((out / SPEC_FILE).read_text())
    assert doc["versions"]["git"] == "0" * 40  # the code it was created with stays
    assert len(doc["code_changes"]) == 1 and doc["spec"]["throws"] == 10


def test_an_invalid_campaign_json_is_one_clear_error(tmp_path):
    out = tmp_path / "c"
    run_campaign(SPEC, out, fly=FakeFlight(SPEC), progress=False)
    (out / SPEC_FILE).write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        run_campaign(SPEC, out, fly=FakeFlight(SPEC), resume=True, progress=False)


def test_the_store_file_alone_is_complete_after_the_end(tmp_path):
    """Issue 17, 8: after a kill, rows live in throws.sqlite-wal until the next writer; at
    the end of a run (a resume included) the store folds the WAL into throws.sqlite."""
    out = tmp_path / "c"
    run_campaign(SPEC, out, fly=FakeFlight(SPEC), progress=False)
    lone = tmp_path / "lone.sqlite"
    shutil.copy(out / STORE_FILE, lone)  # without its -wal and -shm
    with sqlite3.connect(lone) as con:
        assert con.execute("SELECT COUNT(*) FROM throws").fetchone()[0] == SPEC.throws
    assert len(load_results(out)) == SPEC.throws


def _children(pid: int) -> set[int]:
    out = set()
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.add(int(d))
            except (OSError, IndexError, ValueError):
                pass
    return out


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc to find the workers")
def test_workers_die_with_a_sigkilled_parent(tmp_path):
    """Issue 17, 7: SIGKILL of the parent of a 2-worker campaign left its workers idle forever."""
    out = tmp_path / "c"
    script = textwrap.dedent(
        f"""
        from quadrecover.campaign import CampaignSpec, run_campaign
        from quadrecover.campaign.fake import FakeFlight
        spec = CampaignSpec(envelope="outdoor", throws=400, seed=3)
        run_campaign(spec, {str(out)!r}, fly=FakeFlight(spec, delay=0.05), workers=2, progress=False)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], start_new_session=True)
    workers: set[int] = set()
    try:
        deadline = time.time() + 60
        while time.time() < deadline and len(workers) < 2:
            workers = _children(proc.pid)
            time.sleep(0.1)
        assert len(workers) >= 2, "the campaign's workers never started"
        time.sleep(0.5)  # they are flying
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    deadline = time.time() + 5.0
    while time.time() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.1)
    left = [w for w in workers if _alive(w)]
    for w in left:  # do not leave them behind even when the test fails
        os.kill(w, signal.SIGKILL)
    assert not left, f"workers {left} outlived their parent by 5 s"


def test_an_unreadable_lock_is_refused_not_taken_over(tmp_path):
    out = tmp_path / "c"
    out.mkdir()
    (out / LOCK_FILE).write_text("")  # another writer between creating and filling it
    with pytest.raises(ConfigError, match="cannot be read"):
        run_campaign(SPEC, out, fly=FakeFlight(SPEC), progress=False)
    assert (out / LOCK_FILE).exists()
