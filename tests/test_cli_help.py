"""One CLI vocabulary (issue 19, CLI): every default and an example in every --help, --version
with the git commit, --seed the master seed and --index the throw on every verb, the listing
verbs, the --resume command on Ctrl-C, a bench readable in 80 columns."""

import argparse
import shlex
import subprocess
from pathlib import Path

import pytest

from quadrecover.cli.main import build_parser, main

ROOT = Path(__file__).resolve().parents[1]


def verb_parsers():
    """(name, parser) of every verb and sub-verb (``export euroc``)."""

    def subparsers(p):
        return [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]

    out = []
    for sub in subparsers(build_parser()):
        for name, p in sub.choices.items():
            out.append((name, p))
            out += [(f"{name} {n}", q) for s in subparsers(p) for n, q in s.choices.items()]
    return out


VERBS = verb_parsers()


def _in_required_group(p, action) -> bool:
    return any(action in g._group_actions and g.required for g in p._mutually_exclusive_groups)


@pytest.mark.parametrize("name, parser", VERBS, ids=[n for n, _ in VERBS])
def test_help_shows_every_default_and_an_example(name, parser, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    raw = parser.format_help()
    assert max(map(len, raw.splitlines())) <= 80, name  # an 80-column terminal, examples included
    text = " ".join(raw.split())
    formatter = parser._get_formatter()
    for a in parser._actions:
        if a.help == argparse.SUPPRESS or not a.option_strings or a.nargs == 0 or a.required:
            continue  # hidden, positional, a flag (off unless given) or required: no default to show
        if isinstance(a, argparse._SubParsersAction) or _in_required_group(parser, a):
            continue
        shown = " ".join(formatter._expand_help(a).split())
        assert shown in text and "default" in shown.lower(), f"{name} {a.option_strings[0]}: {shown!r}"
    assert "example" in parser.epilog


def test_the_top_level_help_describes_the_project_and_every_verb(monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    raw = build_parser().format_help()
    assert max(map(len, raw.splitlines())) <= 80
    text = " ".join(raw.split())
    assert "thrown into the air and recovers by itself" in text and "--version" in text
    assert all(name.split()[0] in text for name, _ in VERBS) and "examples:" in text


def examples(parser) -> list[str]:
    return [line.strip() for line in (parser.epilog or "").splitlines() if line.startswith("  quadrecover ")]


def test_every_example_parses_with_the_real_parser():
    parser = build_parser()
    listed = examples(parser) + [e for _, p in VERBS for e in examples(p)]
    assert len(listed) >= len(VERBS)
    for example in listed:
        parser.parse_args(shlex.split(example)[1:])  # SystemExit(2) on a stale flag


def test_version_prints_the_version_and_git_commit(capsys):
    from quadrecover import __version__

    commit = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    out = capsys.readouterr().out
    assert exc.value.code == 0 and f"quadrecover {__version__}" in out and commit and commit in out


def test_seed_is_the_master_seed_and_index_the_throw_on_every_verb():
    p = build_parser()
    a = p.parse_args(["throw", "--seed", "12", "--index", "3"])
    assert (a.seed, a.index, a.envelope) == (12, 3, None)  # None: outdoor (the run's default)
    b = p.parse_args(["best-flight", "--seed", "12", "--index", "3", "4"])
    assert (b.seed, b.index) == (12, [3, 4])
    for verb in (
        ["campaign", "--throws", "2"],
        ["sweep", "--param", "vehicle.mass", "--factors", "1", "--throws", "2"],
    ):
        assert p.parse_args([*verb, "--seed", "12"]).seed == 12


def test_every_verb_draws_from_the_outdoor_envelope_by_default():
    from quadrecover.cli.campaign import DEFAULTS

    p = build_parser()
    assert DEFAULTS["envelope"] == "outdoor"
    assert (
        p.parse_args(["sweep", "--param", "vehicle.mass", "--factors", "1", "--throws", "1"]).envelope
        == "outdoor"
    )
    for name, parser in VERBS:
        for a in parser._actions:
            if "--envelope" in a.option_strings:
                assert a.default in (None, "outdoor"), name
                assert a.default == "outdoor" or "default outdoor" in a.help or "default: outdoor" in a.help


def test_the_old_master_seed_flag_names_the_new_spelling(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["throw", "--master-seed", "3", "--seed", "7"])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert (
        exc.value.code == 2
        and "--master-seed was renamed" in err
        and "--seed S and the throw is --index I" in err
    )
    assert "--master-seed" not in build_parser().parse_args(["throw"]).__dict__  # hidden, stores nothing


def test_throw_with_campaign_refuses_a_seed_of_its_own(tmp_path, capsys):
    from quadrecover.campaign.fake import FakeFlight
    from quadrecover.campaign.runner import run_campaign
    from quadrecover.campaign.spec import CampaignSpec

    spec = CampaignSpec(envelope="outdoor", throws=1, seed=4)
    run_campaign(spec, tmp_path / "c", fly=FakeFlight(spec), workers=1, progress=False)
    assert main(["throw", "--campaign", str(tmp_path / "c"), "--index", "0", "--seed", "3"]) == 2
    assert "re-flies the campaign's own throw and world: no --seed" in capsys.readouterr().err


@pytest.mark.parametrize("verb", ["campaign", "sweep"])
def test_ctrl_c_prints_the_command_that_resumes(verb, tmp_path, capsys, monkeypatch):
    import quadrecover.campaign.runner as runner

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "run_campaign", interrupted)
    monkeypatch.setattr(f"quadrecover.cli.{verb}.run_campaign", interrupted, raising=False)
    argv = {
        "campaign": ["campaign", "--throws", "3", "--vo", "none", "--seed", "5"],
        "sweep": ["sweep", "--param", "vehicle.mass", "--factors", "1", "--throws", "3", "--seed", "5"],
    }[verb]
    monkeypatch.chdir(tmp_path)  # the default --out is relative
    assert main(argv) == 130
    err = capsys.readouterr().err.strip()
    assert "interrupted; continue with: quadrecover " in err
    again = shlex.split(err.split("continue with: ", 1)[1])
    args = build_parser().parse_args(again[1:])
    assert args.resume and args.out and args.seed == 5 and args.throws == 3


def test_faults_lists_every_fault_with_its_arguments_defaults_and_description(capsys):
    from quadrecover.cli.faults import fault_docs
    from quadrecover.world.faults import FAULTS

    docs = fault_docs()
    assert set(docs) == set(FAULTS)  # every fault described in world/faults.py, none invented
    for name, (args, text) in docs.items():
        assert len(args) == len(FAULTS[name]) and text, name
    assert main(["faults"]) == 0
    out = capsys.readouterr().out
    assert "camera_blackout[:start:duration]  (defaults: start=4, duration=0.5)" in out
    assert max(map(len, out.splitlines())) <= 80
    assert main(["faults", "nope"]) == 2


def test_config_list_gives_every_key_with_its_default_and_unit(capsys):
    from quadrecover.cli.config import set_keys, world_keys
    from quadrecover.onboard.stack import OnboardConfig
    from quadrecover.world.spec import check_world_overrides

    stack, world = {k: (v, u) for k, v, u, _ in set_keys()}, {k: (v, u) for k, v, u, _ in world_keys()}
    OnboardConfig.load(overrides={k: v for k, (v, _) in stack.items()})  # every listed key is a --set key
    check_world_overrides({k: v for k, (v, _) in world.items()})  # and a --world-set key
    assert stack["control.position.p_xy"][1] == "1/s^2" and stack["attitude.omega_max"][1] == "rad/s"
    assert stack["mission.flip.rate"][1] == "rad/s" and stack["stack.output"] == ("rotors", "")
    # a comment block above a run of keys: units paired in order, or named with the key
    assert world["imu.gyro_bias"][1] == "rad/s" and world["imu.acc_bias"][1] == "m/s^2"
    assert stack["stack.attitude_prediction_tilt_min"][1] == "rad"
    assert world["imu.misalignment"][1] != "1"  # its block's first unit is the scale factors'
    assert world["vehicle.mass"][1] == "kg" and world["link.latency"][1] == "s"
    assert world["vehicle.thrust_max"][1] == "N per rotor" and world["camera.fx"][1] == "px"
    assert main(["config", "--list", "wind."]) == 0
    out = capsys.readouterr().out
    assert "wind.gust_duration" in out and "vehicle.mass" not in out


def test_a_hash_inside_a_yaml_value_is_not_its_comment(tmp_path):
    from quadrecover.cli.config import key_units

    f = tmp_path / "x.yaml"
    f.write_text('a:\n  name: "x # kg"  # m, a length\n  # s and m/s^2, two\n  b: 1\n  c: 2\n\n  d: [1, 2]\n')
    assert key_units(f) == {"a.name": "m", "a.b": "s", "a.c": "m/s^2", "a.d": ""}


def test_bench_table_fits_80_columns():
    from quadrecover.benchtools import BenchResult
    from quadrecover.cli.bench import format_results

    results = [
        BenchResult(
            "whole throw, vo=none, gust, 4 deg slope (11.3 s simulated)",
            87.2,
            80.1,
            "x real time",
            9,
            "aim >= 100x",
        ),
        BenchResult(
            "VO own per frame while tracking (752x480)",
            1310.0,
            1500.0,
            "us",
            400,
            "aim <= 5000 us (>= 4x the 50 Hz frame budget)",
        ),
    ]
    lines = format_results(results, 80)
    assert max(map(len, lines)) <= 80
    text = " ".join(" ".join(lines).split())
    for r in results:
        assert r.name in text and f"median {r.median:.2f} {r.unit}" in text and r.note in text
