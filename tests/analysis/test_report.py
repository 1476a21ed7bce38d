"""Report: every number in report.json equals the same number recomputed from the store; the
page states what it measured (success as flown, provenance, labels), lists every throw with
the command that flies it again, and renders in headless Chromium from one file."""

import base64
import json
import math
import re
import shlex
import shutil
import sqlite3
import subprocess
from html.parser import HTMLParser

import numpy as np
import pandas as pd
import pytest

from quadrecover.analysis.report import (
    RATE_BINS_DPS,
    SPEED_BINS,
    THROW_COLUMNS,
    refly_command,
    write_report,
)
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


def test_report_has_both_controllers_side_by_side_in_one_file(campaigns):
    _, html, numbers = campaigns
    assert set(numbers["groups"]) == {"outdoor/paper/own", "outdoor/ardupilot/own"}
    text = html.read_text()
    # every figure is embedded: the page's images are exactly the PNG files written beside it
    embedded = set(re.findall(r'<img src="data:image/png;base64,([^"]+)"', text))
    assert len(re.findall(r"<img ", text)) == len(embedded)
    written = {base64.b64encode(f.read_bytes()).decode() for f in html.parent.glob("*.png")}
    assert embedded == written
    for name in (
        "success_rate.png",
        "time_to_lock.png",
        "grid_rate_speed.png",
        "success_vs_tilt.png",
        "success_vs_release.png",
        "failure_classes.png",
    ):
        assert (html.parent / name).is_file()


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


# ---- what the page states: success as flown, labels, provenance, every throw --------------


class Tables(HTMLParser):
    """Cell texts of every table with an id: {id: [row, ...]}, a row a list of cell texts
    with the row's class as ``row.cls``."""

    class Row(list):
        cls = ""

    def __init__(self, text: str):
        super().__init__()
        self.tables: dict[str, list] = {}
        self._table = self._row = self._cell = None
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table" and "id" in a:
            self._table = self.tables.setdefault(a["id"], [])
        elif tag == "tr" and self._table is not None:
            self._row = self.Row()
            self._row.cls = a.get("class") or ""
            self._table.append(self._row)
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append("".join(self._cell).strip())
            self._cell = None
        elif tag == "table":
            self._table = self._row = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


SET = {"control.thrust.stage1_thrust": "paper"}
WORLD = {"wind.mean_W": [1.0, 0.0, 0.0]}


@pytest.fixture(scope="module")
def vision_and_not(tmp_path_factory):
    """A --vo own and a --vo none campaign on the same throws (the same --world-set, a --set
    only on the first), and best-flight verdicts for some failures of the first."""
    root = tmp_path_factory.mktemp("vo")
    specs = {
        "own": CampaignSpec(
            envelope="outdoor", throws=60, seed=2, vo="own", config_overrides=SET, world_overrides=WORLD
        ),
        "none": CampaignSpec(envelope="outdoor", throws=60, seed=2, vo="none", world_overrides=WORLD),
    }
    for name, spec in specs.items():
        run_campaign(spec, root / name, fly=FakeFlight(spec), workers=1, progress=False)
    failed = [r[0] for r in query(root / "own", "SELECT idx FROM throws WHERE success = 0 ORDER BY idx")]
    rows = [
        {"index": failed[0], "world": "campaign's true world", "best_flight_recovers": True},
        {"index": failed[1], "world": "campaign's true world", "best_flight_recovers": False},
        {"index": failed[2], "world": "nominal", "best_flight_recovers": True},  # another world: not used
    ]
    (root / "own" / "best_flight.json").write_text(json.dumps(rows))
    html = write_report(root / "own")
    numbers = json.loads((root / "own" / "report.json").read_text())
    return root, html.read_text(), numbers, failed


def test_success_definition_as_flown_differs_between_vision_and_not(vision_and_not):
    _, text, numbers, _ = vision_and_not
    rows = Tables(text).tables["definitions"][1:]
    by_label = dict((label, definition) for label, definition in rows)
    own = numbers["groups"]["outdoor/paper/own"]
    none = numbers["groups"]["outdoor/paper/none"]
    assert by_label[own["label"]].startswith("position lock: stage 5 reached")
    assert "within 0.3 m of the locked point" in by_label[own["label"]]
    assert by_label[none["label"]].startswith("height hold (--vo none")
    assert "within 0.1 m of the stage-3 reference" in by_label[none["label"]]


def test_compared_campaigns_are_labelled_by_what_differs(vision_and_not):
    _, text, numbers, _ = vision_and_not
    own = numbers["groups"]["outdoor/paper/own"]["label"]
    none = numbers["groups"]["outdoor/paper/none"]["label"]
    assert own == "--vo own, --set control.thrust.stage1_thrust=paper"
    assert none == "--vo none, no --set control.thrust.stage1_thrust"
    assert [r[0] for r in Tables(text).tables["success"][1:]] == [none, own]  # the page shows them


def test_release_to_lock_is_compared_with_the_paper_only_when_vision_ran(vision_and_not):
    root, text, numbers, _ = vision_and_not
    own = numbers["groups"]["outdoor/paper/own"]
    none = numbers["groups"]["outdoor/paper/none"]
    assert none["vs_paper_recovery_time"] is None and none["within_paper_3s"] is None
    locks = [r[0] for r in query(root / "own", "SELECT dt_stage5 FROM throws WHERE success = 1")]
    assert own["vs_paper_recovery_time"]["within_3s"] == sum(t <= 3.0 for t in locks)
    assert own["vs_paper_recovery_time"]["median_s"] == float(np.median(locks))
    cells = {r[0]: r[7] for r in Tables(text).tables["success"][1:]}
    assert cells[none["label"]] == "not compared: no position lock without vision"
    assert cells[own["label"]].startswith(f"median {np.median(locks):.2f} s;")


def test_provenance_rows_show_spec_overrides_commit_and_versions(vision_and_not):
    root, text, numbers, _ = vision_and_not
    table = Tables(text).tables["provenance"]
    assert table[0][1:] == ["own", "none"]
    rows = {r[0]: r for r in table[1:]}
    doc = json.loads((root / "own" / "campaign.json").read_text())
    assert rows["git commit"][1] == doc["versions"]["git"] == rows["git commit"][2]
    for lib in ("quadrecover", "python", "numpy", "numba", "scipy", "pandas"):
        assert rows[lib][1] == doc["versions"][lib]
    assert rows["--set"][1:] == ["control.thrust.stage1_thrust=paper", "none"]
    assert rows["--world-set"][1:] == ["wind.mean_W=[1.0,0.0,0.0]"] * 2
    assert rows["--vo"][1:] == ["own", "none"] and rows["master seed"][1:] == ["2", "2"]
    assert rows["flown with"][1].startswith(
        "quadrecover campaign --envelope outdoor --throws 60 --seed 2 --vo own"
    )
    # the rows that differ between the campaigns are marked, the others not
    assert {r[0] for r in table[1:] if r.cls == "differs"} >= {"--vo", "--set", "directory"}
    assert rows["envelope"].cls == "" and rows["--world-set"].cls == ""


def test_failures_show_best_flights_verdicts(vision_and_not):
    root, text, numbers, failed = vision_and_not
    own = numbers["groups"]["outdoor/paper/own"]
    assert own["best_flight"] == {"recoverable": 1, "not found": 1, "not searched": len(failed) - 2}
    assert sum(f["best_flight"]["recoverable"] for f in own["failure_classes"].values()) == 1
    none = numbers["groups"]["outdoor/paper/none"]
    assert none["best_flight"]["not searched"] == sum(f["count"] for f in none["failure_classes"].values())
    verdict = {(t["campaign"], t["idx"]): t["best_flight"] for t in numbers["throws"]}
    assert verdict[("own", failed[0])] == "recoverable" and verdict[("own", failed[1])] == "not found"
    assert verdict[("own", failed[2])] == "not searched"  # searched in the nominal world only
    ok = query(root / "own", "SELECT MIN(idx) FROM throws WHERE success = 1")[0][0]
    assert verdict[("own", ok)] == ""
    info = numbers["provenance"]["campaigns"][0]["best_flight"]
    assert (info["used"], info["ignored"]) == (2, 1)


def test_every_throw_is_listed_with_its_release_state_and_command(vision_and_not):
    root, text, numbers, _ = vision_and_not
    table = Tables(text).tables["throws"]
    assert len(table) - 1 == len(numbers["throws"]) == 120
    stored = {
        r[0]: r[1:]
        for r in query(
            root / "none", "SELECT idx, outcome, failure_class, rel_tilt_deg, rel_speed FROM throws"
        )
    }
    for t in numbers["throws"]:
        if t["campaign"] == "none":
            outcome, cls, tilt, speed = stored[t["idx"]]
            assert (t["outcome"], t["failure_class"], t["rel_tilt_deg"], t["rel_speed"]) == (
                outcome,
                cls,
                tilt,
                speed,
            )
    row = next(r for r in table[1:] if r[0] == "none" and r[1] == "7")
    spec = CampaignSpec.from_json(json.loads((root / "none" / "campaign.json").read_text())["spec"])
    assert row[-1] == refly_command(spec.to_json(), 7)


def test_the_refly_command_flies_the_campaigns_throw():
    """Parsed by the CLI, the command names the throw, the stack and the world the campaign flew."""
    from quadrecover.campaign.flight import scenario_for
    from quadrecover.cli.campaign import parse_overrides
    from quadrecover.cli.main import build_parser
    from quadrecover.world.faults import with_faults
    from quadrecover.world.scenario import throw_for_index

    spec = CampaignSpec(
        envelope="indoor",
        throws=20,
        seed=12345,
        vo="none",
        controller="ardupilot",
        faults=("camera_blackout",),
        duration=12.5,
        config_overrides={"control.thrust.stage1_thrust": "paper", "stack.output": "rates_thrust"},
        world_overrides={"imu.gyro_bias": [0.05, 0, 0], "vehicle.mass": 0.516},
        vehicle_spread="realistic",
        envelope_scale=1.25,
        binning=1,
    )
    cmd = shlex.split(refly_command(spec.to_json(), 11))
    assert cmd[:2] == ["quadrecover", "throw"]
    args = build_parser().parse_args(cmd[1:])
    assert (args.envelope, args.seed, args.index) == ("indoor", 12345, 11)
    assert (args.vo, args.controller, args.duration) == ("none", "ardupilot", 12.5)
    assert (args.vehicle_spread, args.envelope_scale, args.faults) == ("realistic", 1.25, ["camera_blackout"])
    assert args.binning == 1
    assert parse_overrides(args.overrides) == spec.config_overrides
    assert parse_overrides(args.world_overrides, "--world-set") == spec.world_overrides
    flown = with_faults(
        throw_for_index(args.envelope, args.seed, args.index, args.envelope_scale), args.faults
    )
    assert flown == scenario_for(spec, 11)


def test_a_campaign_without_throws_still_gets_a_page(tmp_path):
    spec = CampaignSpec(envelope="outdoor", throws=0, seed=1)
    run_campaign(spec, tmp_path / "empty", fly=FakeFlight(spec), workers=1, progress=False)
    text = write_report(tmp_path / "empty", companions=False).read_text()
    assert (
        "Provenance" in text and json.loads((tmp_path / "empty" / "report.json").read_text())["throws"] == []
    )


# ---- the page in a browser -----------------------------------------------------------------

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    # the browser's own traffic off, so that what the net log holds is the page's
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-default-apps",
    "--disable-extensions",
    "--host-resolver-rules=MAP * ~NOTFOUND",  # and nothing leaves the machine
)


def chromium(tmp_path, *args) -> subprocess.CompletedProcess:
    exe = shutil.which("chromium")
    if exe is None:
        pytest.fail(
            "chromium is not on PATH: install Debian's chromium (apt-get install chromium), as .ci/run does"
        )
    profile = tmp_path / f"profile{len(list(tmp_path.glob('profile*')))}"
    return subprocess.run(
        [exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def page_requests(tmp_path, url: str, screenshot=None) -> list[str]:
    """The URLs the page at `url` asked the network for (Chromium's net log), other than
    file: and data: ones."""
    log = tmp_path / f"net{len(list(tmp_path.glob('net*')))}.json"
    shot = [f"--screenshot={screenshot}", "--window-size=1200,2000"] if screenshot else ["--dump-dom"]
    chromium(tmp_path, f"--log-net-log={log}", *shot, url)
    net = json.loads(log.read_text())
    start = net["constants"]["logEventTypes"]["URL_REQUEST_START_JOB"]
    urls = []
    for event in net["events"]:
        p = event.get("params", {})
        # the page's requests carry its file:// isolation key; the browser's own carry others
        if event["type"] == start and "url" in p and p.get("network_isolation_key", "").startswith("file://"):
            if not p["url"].startswith(("file:", "data:")):
                urls.append(p["url"])
    return urls


def test_the_page_renders_in_headless_chromium_without_external_requests(vision_and_not, tmp_path):
    from PIL import Image

    root, _, _, _ = vision_and_not
    png = tmp_path / "page.png"
    assert page_requests(tmp_path, (root / "own" / "report.html").as_uri(), screenshot=png) == []
    pixels = np.asarray(Image.open(png).convert("L"), dtype=float)
    assert pixels.shape == (2000, 1200)
    assert pixels.std() > 20 and (pixels < 128).mean() > 0.01  # text, tables and figures: not blank
    # the check sees a request when a page makes one
    probe = tmp_path / "probe.html"
    probe.write_text('<html><body><img src="http://example.invalid/x.png"></body></html>')
    assert page_requests(tmp_path, probe.as_uri()) == ["http://example.invalid/x.png"]


def test_the_throw_table_sorts_by_a_clicked_column_in_chromium(vision_and_not, tmp_path):
    _, text, numbers, _ = vision_and_not
    col = [h for _, h, _ in THROW_COLUMNS].index("release tilt (deg)")
    clicked = tmp_path / "clicked.html"
    click = f'const th = document.querySelectorAll("#throws thead th")[{col}]; th.click(); th.click();'
    clicked.write_text(text.replace("</body>", f"<script>{click}</script></body>"))
    rows = Tables(chromium(tmp_path, "--dump-dom", clicked.as_uri()).stdout).tables["throws"][1:]
    shown = [float(r[col]) for r in rows]
    assert len(shown) == 120 and shown != [round(t["rel_tilt_deg"]) for t in numbers["throws"]]
    assert shown == sorted(shown, reverse=True)  # descending after two clicks, as numbers


def test_the_report_lists_the_shared_throws_that_ended_differently():
    import pandas as pd

    from quadrecover.analysis.report import outcome_differences

    def rows(group, outcomes, classes, idx=(0, 1, 2)):
        n = len(idx)
        return pd.DataFrame(
            {
                "idx": list(idx),
                "envelope": ["outdoor"] * n,
                "seed": [3] * n,
                "_group": [group] * n,
                "outcome": outcomes,
                "failure_class": classes,
            }
        )

    a = rows("a", ["recovered", "crashed", "crashed"], ["", "ground_contact_stage1", "ground_contact_stage2"])
    b = rows("b", ["recovered", "recovered", "crashed"], ["", "", "ground_contact_stage1"], idx=(0, 1, 2))
    c = rows("c", ["recovered"], [""], idx=(7,))  # flown by one campaign only: not shared
    d = outcome_differences(pd.concat([a, b, c]))
    assert d["shared"] == 0  # throw 7 is not flown by a and b, and 0-2 not by c
    d = outcome_differences(pd.concat([a, b]))
    assert d["shared"] == 3
    assert d["throws"] == [
        {"idx": 1, "outcomes": {"a": "crashed ground_contact_stage1", "b": "recovered"}},
        {"idx": 2, "outcomes": {"a": "crashed ground_contact_stage2", "b": "crashed ground_contact_stage1"}},
    ]
    assert outcome_differences(a) == {"shared": 0, "throws": []}
