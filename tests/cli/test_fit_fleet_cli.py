"""`dpflex fit-fleet`: telemetry in, a fleet that `dpflex simulate` runs and a report out;
exit code 2 and nothing written on bad input."""

from __future__ import annotations

import json

import pytest

from dpflex.cli import main
from dpflex.core.fit.synthetic import simulate_telemetry
from dpflex.core.fleet_gen import generate_fleet
from dpflex.io.fleet_csv import read_fleet_csv
from dpflex.io.profile_csv import profile_to_csv
from dpflex.io.telemetry_csv import telemetry_to_csv
from dpflex.scenarios.measured import measured_profile


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Three buildings, 7 hot July days of Greensboro weather; the third never cools."""
    folder = tmp_path_factory.mktemp("fit")
    profile = measured_profile(weather_site="greensboro", start="07-08", days=7,
                               t_step_min=5, n_buildings=3).profile
    fleet = generate_fleet(3, seed=21, spread=0.15)
    telemetry = simulate_telemetry(fleet, profile, seed=4, hvac_disabled=[False, False, True])
    paths = {"telemetry": folder / "telemetry.csv", "profile": folder / "profile.csv"}
    paths["telemetry"].write_text(telemetry_to_csv(telemetry))
    paths["profile"].write_text(profile_to_csv(profile))
    return paths, fleet


def test_fit_fleet_writes_a_fleet_that_simulate_runs(inputs, tmp_path, capsys):
    paths, truth = inputs
    out, report = tmp_path / "fleet.csv", tmp_path / "report.json"
    code = main(["fit-fleet", "--telemetry", str(paths["telemetry"]), "--profile",
                 str(paths["profile"]), "--out", str(out), "--report", str(report), "--quiet"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["kept"] == 2
    fleet = read_fleet_csv(out)
    assert fleet.building_id == truth.building_id[:2]
    rc = fleet.thermal_resistance_c_per_kw * fleet.thermal_capacitance_kwh_per_c
    true_rc = (truth.thermal_resistance_c_per_kw * truth.thermal_capacitance_kwh_per_c)[:2]
    assert rc == pytest.approx(true_rc, rel=0.1)
    data = json.loads(report.read_text())
    assert data["kind"] == "dpflex.fleet_fit_report" and data["telemetry"]["sha256"]
    rows = {b["building_id"]: b for b in data["buildings"]}
    idle = rows[truth.building_id[2]]
    assert idle["verdict"] == "poorly identified" and not idle["in_fleet"]
    assert "no HVAC cycling" in idle["reasons"][0]
    # the fitted fleet runs in the closed loop
    run = tmp_path / "run"
    assert main(["simulate", "--fleet", str(out), "--profile", str(paths["profile"]),
                 "--epsilon", "0.5", "--sensitivity-kw", "3", "--steps", "12", "--controller",
                 "greedy", "--seed", "1", "--out", str(run), "--quiet"]) == 0
    assert (run / "timeseries.csv").is_file()


def test_bad_telemetry_exits_2_and_writes_nothing(inputs, tmp_path, capsys):
    paths, _ = inputs
    bad = tmp_path / "bad.csv"
    text = paths["telemetry"].read_text().splitlines()
    cells = text[5].split(",")
    cells[2] = "296.15"
    text[5] = ",".join(cells)
    bad.write_text("\n".join(text) + "\n")
    out, report = tmp_path / "fleet.csv", tmp_path / "report.json"
    code = main(["fit-fleet", "--telemetry", str(bad), "--profile", str(paths["profile"]),
                 "--out", str(out), "--report", str(report), "--quiet"])
    assert code == 2
    err = capsys.readouterr().err
    assert "bad.csv, row 5 (line 6), column 'temp_indoor_c'" in err
    assert not out.exists() and not report.exists()


def test_without_any_electric_power_exits_2_naming_it(inputs, tmp_path, capsys):
    paths, _ = inputs
    lines = paths["telemetry"].read_text().splitlines()
    header = lines[0].split(",")
    keep = [i for i, c in enumerate(header) if c not in ("hvac_power_kw", "cop")]
    stripped = tmp_path / "t.csv"
    stripped.write_text("\n".join(",".join(line.split(",")[i] for i in keep)
                                  for line in lines) + "\n")
    out = tmp_path / "fleet.csv"
    code = main(["fit-fleet", "--telemetry", str(stripped), "--profile",
                 str(paths["profile"]), "--out", str(out), "--quiet"])
    assert code == 2
    assert "hvac_power_kw" in capsys.readouterr().err and not out.exists()
    # with the power given and no cop, R assumes cop 2.5 and the report says so
    report = tmp_path / "r.json"
    assert main(["fit-fleet", "--telemetry", str(stripped), "--profile",
                 str(paths["profile"]), "--hvac-power-kw", "5.6", "--out", str(out),
                 "--report", str(report), "--quiet"]) == 0
    first = json.loads(report.read_text())["buildings"][0]
    assert first["cop_assumed"] and first["hvac_power_kw"] == 5.6
    assert any("R cannot be separated from the cop" in n for n in first["not_separable"])


def test_a_profile_that_does_not_cover_the_telemetry_exits_2(inputs, tmp_path, capsys):
    paths, _ = inputs
    short = tmp_path / "p.csv"
    short.write_text("\n".join(paths["profile"].read_text().splitlines()[:1000]) + "\n")
    code = main(["fit-fleet", "--telemetry", str(paths["telemetry"]), "--profile", str(short),
                 "--out", str(tmp_path / "f.csv"), "--quiet"])
    assert code == 2
    assert "the weather must cover every sample" in capsys.readouterr().err
