"""Report: every number in report.json equals the same number recomputed from the store."""

import json
import math
import sqlite3

import numpy as np
import pandas as pd
import pytest

from quadrecover.analysis.report import RATE_BINS_DPS, SPEED_BINS, write_report
from quadrecover.analysis.stats import wilson_interval
from quadrecover.campaign import CampaignSpec, run_campaign
from quadrecover.campaign.fake import FakeFlight
from quadrecover.cli.main import main


@pytest.fixture(scope="module")
def campaigns(tmp_path_factory):
    root = tmp_path_factory.mktemp("campaigns")
    for controller in ("paper", "ardupilot"):
        spec = CampaignSpec(envelope="outdoor", throws=150, seed=4, controller=controller)
        run_campaign(spec, root / controller, fly=FakeFlight(spec), workers=1, progress=False)
    html = write_report(root / "paper")
    return root, html, json.loads((root / "paper" / "report.json").read_text())


def query(path, sql):
    with sqlite3.connect(path / "throws.sqlite") as con:
        return con.execute(sql).fetchall()


def test_report_has_both_controllers_side_by_side(campaigns):
    _, html, numbers = campaigns
    assert set(numbers["groups"]) == {"outdoor/paper/own", "outdoor/ardupilot/own"}
    text = html.read_text()
    for name in (
        "success_rate.png",
        "time_to_lock.png",
        "grid_rate_speed.png",
        "success_vs_tilt.png",
        "failure_classes.png",
    ):
        assert name in text and (html.parent / name).is_file()


@pytest.mark.parametrize("controller", ["paper", "ardupilot"])
def test_report_numbers_equal_those_recomputed_from_the_store(campaigns, controller):
    root, html, numbers = campaigns
    d = root / controller
    g = numbers["groups"][f"outdoor/{controller}/own"]
    n, k = query(d, "SELECT COUNT(*), SUM(success) FROM throws")[0]
    assert (g["n"], g["successes"]) == (n, k)
    assert g["success_rate"] == k / n
    assert g["wilson95"] == list(wilson_interval(k, n))
    locks = [r[0] for r in query(d, "SELECT dt_lock FROM throws WHERE success = 1 AND dt_lock IS NOT NULL")]
    assert g["release_to_lock_s"]["median"] == float(np.median(locks))
    assert g["release_to_lock_s"]["n"] == len(locks)
    for s in (1, 2, 3, 4):
        durs = [r[0] for r in query(d, f"SELECT dur_stage{s} FROM throws WHERE dur_stage{s} IS NOT NULL")]
        assert g["time_in_stage_s"][str(s)]["median"] == float(np.median(durs))
    # failure classes with the throws to replay
    rows = query(
        d, "SELECT failure_class, COUNT(*), MIN(idx) FROM throws WHERE success = 0 GROUP BY failure_class"
    )
    assert {c: (cnt, lo) for c, cnt, lo in rows} == {
        c: (f["count"], f["indices"][0]) for c, f in g["failure_classes"].items()
    }
    for _c, f in g["failure_classes"].items():
        assert f["replay"] == f"quadrecover throw --campaign {d} --index {f['indices'][0]}"
    # the envelope table over successful throws
    acc, rate, speed = query(
        d,
        "SELECT MAX(m_peak_acc_imu), MAX(m_peak_rate_truth), MAX(m_peak_speed_truth) FROM throws WHERE success = 1",
    )[0]
    env = g["envelope_successful"]
    assert env["max_acc_imu"] == acc and env["max_speed_truth"] == speed
    assert env["max_rate_truth_dps"] == pytest.approx(math.degrees(rate), rel=1e-12)
    # one cell of the rate × speed grid, counted in SQL
    r0, r1 = RATE_BINS_DPS["outdoor"][1:3]
    s0, s1 = SPEED_BINS["outdoor"][0:2]
    cell_n, cell_k = query(
        d,
        f"SELECT COUNT(*), COALESCE(SUM(success), 0) FROM throws WHERE rel_rate_dps >= {r0} AND rel_rate_dps < {r1} AND rel_speed >= {s0} AND rel_speed < {s1}",
    )[0]
    assert (g["grid_rate_speed"]["n"][0][1], g["grid_rate_speed"]["k"][0][1]) == (cell_n, cell_k)
    assert sum(map(sum, g["grid_rate_speed"]["n"])) == n
    # and the page shows the same rate
    assert f"{100 * k / n:.1f} %" in html.read_text()


def test_report_verb_prints_the_summary(campaigns, capsys):
    root, _, numbers = campaigns
    assert main(["report", str(root / "paper")]) == 0
    out = capsys.readouterr().out
    g = numbers["groups"]["outdoor/paper/own"]
    assert f"{g['successes']}/{g['n']} recovered" in out


def test_report_verb_on_a_non_campaign_is_one_line_error(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "not a campaign directory" in capsys.readouterr().err


def test_final_stage_is_lock_only_with_vision_on_the_papers_stack(campaigns):
    from quadrecover.analysis.report import final_stage

    assert (
        final_stage("paper", "own") == 5
        and final_stage("paper", "none") == 3
        and final_stage("ardupilot", "own") == 3
    )
    root, _, numbers = campaigns
    g = numbers["groups"]["outdoor/ardupilot/own"]
    finals = [
        r[0]
        for r in query(
            root / "ardupilot", "SELECT dt_stage3 FROM throws WHERE success = 1 AND dt_stage3 IS NOT NULL"
        )
    ]
    assert g["final_stage"] == 3 and g["release_to_final_s"]["median"] == float(np.median(finals))


def test_two_variants_of_one_controller_are_kept_apart(campaigns, tmp_path):
    root, _, _ = campaigns
    spec = CampaignSpec(envelope="outdoor", throws=20, seed=4, controller="ardupilot")
    variant = tmp_path / "ardupilot-variant"
    run_campaign(spec, variant, fly=FakeFlight(spec), workers=1, progress=False)
    write_report(root / "paper", extra=[variant], figures=False)
    groups = json.loads((root / "paper" / "report.json").read_text())["groups"]
    assert groups["outdoor/ardupilot/own [ardupilot]"]["n"] == 150
    assert groups["outdoor/ardupilot/own [ardupilot-variant]"]["n"] == 20
    assert groups["outdoor/paper/own"]["n"] == 150
    write_report(root / "paper")  # leave the shared fixture as it was


def test_a_spread_campaign_reports_success_per_quartile_of_each_drawn_parameter():
    """``by_true_parameter``: the drawn parameter that decides success comes first, its
    quartiles' rates follow it; a parameter that does not matter has a small spread."""
    from quadrecover.analysis.report import by_true_parameter

    rng = np.random.default_rng(4)
    n = 400
    mass = rng.uniform(0.8, 1.2, n)
    noise = rng.uniform(-1.0, 1.0, n)
    success = pd.Series((mass < np.median(mass)).astype(int))
    df = pd.DataFrame({"true_vehicle_mass": mass, "true_imu_gyro_bias_0": noise, "idx": range(n)})
    out = by_true_parameter(df, success)
    assert [d["param"] for d in out] == ["vehicle_mass", "imu_gyro_bias_0"]
    rates = [b["rate"] for b in out[0]["bins"]]
    assert rates[0] == rates[1] == 1.0 and rates[2] == rates[3] == 0.0 and out[0]["spread"] == 1.0
    assert sum(b["n"] for b in out[0]["bins"]) == n and out[1]["spread"] < 0.2
    assert all(b["wilson95"][0] <= b["rate"] <= b["wilson95"][1] for b in out[0]["bins"])


def test_a_run_too_short_to_judge_is_neither_a_success_nor_a_failure():
    """Outcome 'undecided' (the run ended before its hold window fitted) is counted apart:
    the rate is over the decided throws, and no failure class lists it."""
    from quadrecover.analysis.report import compute_report

    df = pd.DataFrame(
        {
            "idx": [0, 1, 2, 3],
            "envelope": "indoor",
            "controller": "paper",
            "vo": "own",
            "outcome": ["recovered", "undecided", "crashed", "recovered"],
            "success": [1, 0, 0, 1],
            "failure_class": ["", "hold_window_incomplete", "ground_contact_stage1", ""],
        }
    )
    (g,) = compute_report(df)["groups"].values()
    assert (g["n"], g["successes"], g["undecided"]) == (3, 2, 1)
    assert g["success_rate"] == pytest.approx(2 / 3)
    assert set(g["failure_classes"]) == {"ground_contact_stage1"}
