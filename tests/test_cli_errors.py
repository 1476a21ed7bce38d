"""User errors on the command line are one line and exit 2, never a traceback (issue 17, 9)."""

import pytest

from quadrecover.cli.main import main
from quadrecover.config import ConfigError, load_yaml, merge_overrides


def one_line_error(capsys, argv, match):
    with pytest.raises(SystemExit) as exc:  # argparse's own errors exit 2 with usage
        main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and match in err[-1]


@pytest.mark.parametrize(
    "argv, match",
    [
        (["throw", "--seed", "-1"], "--seed: must be in [0, 2^63)"),
        (["throw", "--index", "-1"], "--index: must be >= 0"),
        (["throw", "--master-seed", "3"], "--master-seed was renamed: the master seed is --seed S"),
        (["best-flight", "--master-seed", "3"], "--master-seed was renamed: the master seed is --seed S"),
        (["campaign", "--throws", "1", "--seed", str(2**70)], "--seed: must be in [0, 2^63)"),
        (["campaign", "--throws", "0"], "--throws: must be >= 1, got 0"),
        (["campaign", "--throws", "2", "--workers", "0"], "--workers: must be >= 1, got 0"),
        (["sweep", "--param", "vehicle.mass", "--factors", "1", "--throws", "0"], "--throws: must be >= 1"),
        (["best-flight", "--index", "-1"], "--index: must be >= 0"),
        (["config"], "the following arguments are required: --list"),
    ],
)
def test_bad_numbers_are_refused_by_the_parser(capsys, argv, match):
    one_line_error(capsys, argv, match)


def test_throw_out_on_a_file_is_one_line(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    for out in (f, f / "under"):
        assert main(["throw", "--vo", "none", "--duration", "0.1", "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "error" in err[0] and str(f) in err[0]


def test_bench_json_on_a_folder_is_refused_before_running(tmp_path, capsys):
    assert main(["bench", "--json", str(tmp_path)]) == 2
    assert "--json" in capsys.readouterr().err


def test_a_throw_into_a_used_folder_leaves_no_stale_plot(tmp_path):
    out = tmp_path / "t"
    out.mkdir()
    (out / "position.png").write_bytes(b"old vision throw")  # what a --vo own throw wrote
    (out / "mine.txt").write_text("a user's file")
    assert main(["throw", "--vo", "none", "--duration", "1.0", "--out", str(out)]) == 0
    assert not (out / "position.png").exists()  # --vo none draws none
    assert (out / "fig6_height.png").exists() and (out / "mine.txt").exists()


def test_a_section_given_a_value_is_an_error_naming_it():
    with pytest.raises(ConfigError, match="override control: a section"):
        merge_overrides({"control": {"a": 1}}, {"control": 1})


def test_a_duplicate_yaml_key_is_an_error(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_text("attitude:\n  k_corr: 0.003\n  k_corr: 0.004\n")
    with pytest.raises(ConfigError, match="duplicate key 'k_corr'"):
        load_yaml(p)


def test_a_duration_too_short_to_judge_after_the_faults_is_refused(tmp_path, capsys):
    """Issue 17: camera_blackout with --duration 8 gave 3/10 although 10/10 re-locked: the
    run ended before a 3 s hold fitted after the blackout."""
    out = tmp_path / "c"
    argv = ["campaign", "--throws", "1", "--vo", "own", "--faults", "camera_blackout", "--out", str(out)]
    assert main([*argv, "--duration", "8"]) == 2
    assert "too short to judge" in capsys.readouterr().err and not out.exists()


def test_the_default_duration_is_lengthened_to_fit_the_faults():
    from quadrecover.cli.campaign import fitting_duration
    from quadrecover.sim import load_criteria
    from quadrecover.world.faults import RECOVERY_TIME

    hold = load_criteria().hold_window
    # blackout 4.0 s + 0.5 s, then a re-lock and a full hold
    assert fitting_duration(("camera_blackout",), True, None, 10.0) == 4.5 + RECOVERY_TIME["vision"] + hold
    assert fitting_duration((), True, None, 10.0) == 10.0
    assert fitting_duration(("imu_spike",), False, None, 10.0) == 10.0  # fits already
    assert fitting_duration(("camera_blackout",), True, 13.0, 10.0) == 13.0  # given, and long enough


def test_python_dash_m_prints_a_user_error_as_one_line(tmp_path):
    """``python -m quadrecover.cli.main`` runs the module as ``__main__``: its error still is one
    line and exit 2 (the verbs raise the imported module's UserError)."""
    import subprocess
    import sys

    argv = ["throw", "--vo", "none", "--world-set", "ground.slope_deg=40", "--out", str(tmp_path)]
    r = subprocess.run(
        [sys.executable, "-m", "quadrecover.cli.main", *argv], capture_output=True, text=True, timeout=120
    )
    err = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(err) == 1 and "slope_deg must be in [0.0, 30.0]" in err[0]
