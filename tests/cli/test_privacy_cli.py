"""`dpflex privacy calibrate` and `dpflex simulate --epsilon-per-day/--location`: one JSON
object on success; exit code 2 with a message naming the option on bad input."""

from __future__ import annotations

import json

import pytest

from dpflex.cli import main
from dpflex.core.accounting import StepMechanism, composed_epsilon
from dpflex.core.fleet_gen import generate_fleet
from dpflex.io.fleet_csv import fleet_to_csv
from dpflex.io.profile_csv import profile_to_csv
from dpflex.scenarios.measured import SERF_LATITUDE, SERF_LONGITUDE, measured_profile

CALIBRATE = ["privacy", "calibrate", "--delta", "1e-6", "--sensitivity-kw", "1",
             "--step-minutes", "10"]


def test_calibrate_prints_one_json_object_with_the_reference_numbers(capsys):
    assert main([*CALIBRATE, "--epsilon-per-day", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["noise_scale_kw"] == 50.0
    assert out["epsilon_per_step"] == pytest.approx(0.02)
    assert out["steps_per_day_private"] == 144
    assert out["per_24h"]["epsilon_pld"] <= 1.0
    assert out["per_24h"]["epsilon_basic"] == pytest.approx(144 / 50.0)
    assert out["per_24h"]["epsilon_pld"] == composed_epsilon(
        [(StepMechanism("laplace", 50.0, 1.0), 144)], 1e-6)
    assert set(out["guarantee"]) >= {"per_step", "per_24h", "per_30d", "per_365d"}


def test_calibrate_at_a_location_counts_only_the_private_steps(capsys):
    assert main([*CALIBRATE, "--epsilon-per-day", "1", "--location",
                 f"{SERF_LATITUDE},{SERF_LONGITUDE}", "--date", "2016-07-15"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert 90 <= out["steps_per_day_private"] < 144
    assert out["noise_scale_kw"] < 50.0
    assert out["per_24h"]["epsilon_pld"] <= 1.0


@pytest.mark.parametrize(("extra", "option"), [
    (["--epsilon-per-day", "0"], "--epsilon-per-day"),
    (["--epsilon-per-day", "nan"], "--epsilon-per-day"),
    (["--epsilon-per-day", "2e6"], "--epsilon-per-day"),
    (["--epsilon-per-day", "1", "--delta", "0.01"], "--delta"),
    (["--epsilon-per-day", "1", "--sensitivity-kw", "-1"], "--sensitivity-kw"),
    (["--epsilon-per-day", "1", "--step-minutes", "0"], "--step-minutes"),
    (["--epsilon-per-day", "1", "--location", "91,0", "--date", "2016-07-15"], "--location"),
    (["--epsilon-per-day", "1", "--location", "40", "--date", "2016-07-15"], "--location"),
    (["--epsilon-per-day", "1", "--location", "40,-105", "--date", "15.7.2016"], "--date"),
    (["--epsilon-per-day", "1", "--location", "40,-105"], "--date"),
])
def test_calibrate_refuses_bad_input_naming_the_option(capsys, extra, option):
    assert main([*CALIBRATE, *extra]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert f"error: {option}:" in captured.err


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("inputs")
    fleet = folder / "fleet.csv"
    profile = folder / "profile.csv"
    fleet.write_text(fleet_to_csv(generate_fleet(4, seed=3)))
    mp = measured_profile(days=1, t_step_min=60, n_buildings=4, start="07-11")
    profile.write_text(profile_to_csv(mp.profile))
    return fleet, profile


def test_simulate_with_a_daily_target_and_a_location(inputs, tmp_path, capsys):
    fleet, profile = inputs
    out = tmp_path / "run"
    assert main(["simulate", "--fleet", str(fleet), "--profile", str(profile),
                 "--epsilon-per-day", "5.81", "--delta", "1e-6", "--sensitivity-kw", "3",
                 "--location", f"{SERF_LATITUDE},{SERF_LONGITUDE}", "--controller", "greedy",
                 "--seed", "1", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    manifest = json.loads((out / "manifest.json").read_text())
    privacy = manifest["privacy"]
    target = privacy["daily_target"]
    assert target["epsilon_per_day"] == 5.81 and target["delta"] == 1e-6
    assert target["achieved_epsilon_per_day"] <= 5.81
    public = privacy["public_steps"]
    assert 0 < public["count"] < 24 and len(public["steps"]) == public["count"]
    b = privacy["scale_kw"]
    assert b == pytest.approx(3.0 / privacy["epsilon"], rel=1e-12)
    acc = privacy["accounting"]
    assert acc["public_steps"] == public["count"]
    assert acc["steps_per_day_private"] == target["steps_per_day_private"] == 24 - public[
        "count"]
    assert acc["guarantee"]["per_24h"]["epsilon_pld"] <= 5.81
    lines = (out / "timeseries.csv").read_text().splitlines()
    header = lines[0].split(",")
    rows = [dict(zip(header, line.split(","), strict=True)) for line in lines[1:]]
    for k in public["steps"]:
        assert float(rows[k]["reference_kw"]) == 0.0


def test_simulate_refuses_both_epsilons_and_a_target_without_delta(inputs, tmp_path, capsys):
    fleet, profile = inputs
    base = ["simulate", "--fleet", str(fleet), "--profile", str(profile),
            "--sensitivity-kw", "3", "--out", str(tmp_path / "run"), "--quiet"]
    with pytest.raises(SystemExit) as both:
        main([*base, "--epsilon", "0.1", "--epsilon-per-day", "1", "--delta", "1e-6"])
    assert both.value.code == 2
    assert "--epsilon-per-day" in capsys.readouterr().err
    with pytest.raises(SystemExit) as no_delta:
        main([*base, "--epsilon-per-day", "1"])
    assert no_delta.value.code == 2 and "--delta" in capsys.readouterr().err
    assert main([*base, "--epsilon-per-day", "1", "--delta", "0.5"]) == 2
    assert "delta" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()
