"""``quadrecover sweep``: one campaign per value of one world parameter, a table and a plot."""

import json

import pandas as pd
import pytest

from quadrecover.analysis.sweep import folder_name, parse_values, plotted, scaled
from quadrecover.campaign.store import load_results
from quadrecover.cli.main import main
from quadrecover.config import ConfigError


def test_values_parse_as_yaml_or_one_comma_list_and_factors_scale_the_nominal():
    assert parse_values(["0.34,0.39"]) == [0.34, 0.39]
    assert parse_values(["[0.05,0,0]", "0.1"]) == [[0.05, 0, 0], 0.1]
    assert scaled(0.43, 0.8) == 0.344 and scaled([1.0, 2.0], 1.5) == [1.5, 3.0]
    assert plotted([0.0, -0.2, 0.1]) == -0.2 and plotted(3) == 3.0
    assert folder_name("wind.mean_W", [3, 0, 0]) == "wind.mean_W=[3,0,0]"
    with pytest.raises(ConfigError, match="factor"):
        scaled(0.43, "x")


SWEEP = ["sweep", "--param", "vehicle.mass", "--throws", "2", "--duration", "2", "--workers", "1", "--quiet"]


def test_a_sweep_flies_the_same_throws_per_value_and_writes_its_table_and_plot(tmp_path):
    out = tmp_path / "sw"
    assert main([*SWEEP, "--factors", "1,1.2", "--out", str(out)]) == 0
    table = pd.read_csv(out / "sweep.csv")
    assert table["x"].tolist() == [1.0, 1.2] and table["throws"].tolist() == [2, 2]
    assert (table["lo"] <= table["rate"]).all() and (table["rate"] <= table["hi"]).all()
    assert (out / "sweep.png").stat().st_size > 10_000
    heavy = load_results(out / "vehicle.mass=0.516")
    nominal = load_results(out / "vehicle.mass=0.43")
    assert heavy["idx"].tolist() == nominal["idx"].tolist() == [0, 1]  # the same throws
    assert json.loads((out / "vehicle.mass=0.516" / "campaign.json").read_text())["spec"][
        "world_overrides"
    ] == {"vehicle.mass": 0.516}
    # a second sweep in the same folder needs --resume, and then the same sweep
    assert main([*SWEEP, "--factors", "1,1.2", "--out", str(out)]) == 2
    assert main([*SWEEP, "--factors", "1,1.3", "--out", str(out), "--resume"]) == 2
    assert main([*SWEEP, "--factors", "1,1.2", "--out", str(out), "--resume"]) == 0
    # another sweep drawn beside it; a folder without a sweep.csv is refused
    other = tmp_path / "other"
    assert main([*SWEEP, "--factors", "1.2", "--out", str(other)]) == 0
    size = (out / "sweep.png").stat().st_size
    assert (
        main([*SWEEP, "--factors", "1,1.2", "--out", str(out), "--resume", "--compare", f"{other}=earlier"])
        == 0
    )
    assert (out / "sweep.png").stat().st_size != size
    assert (
        main([*SWEEP, "--factors", "1,1.2", "--out", str(out), "--resume", "--compare", str(tmp_path)]) == 2
    )


def test_a_sweep_refuses_an_unknown_parameter_or_a_bad_value_by_name(tmp_path, capsys):
    assert (
        main(["sweep", "--param", "vehicle.wings", "--values", "2", "--throws", "1", "--out", str(tmp_path)])
        == 2
    )
    assert "vehicle.wings" in capsys.readouterr().err
    assert (
        main(["sweep", "--param", "vehicle.mass", "--values", "-1", "--throws", "1", "--out", str(tmp_path)])
        == 2
    )
    assert "mass" in capsys.readouterr().err
