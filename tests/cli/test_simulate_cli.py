"""`dpflex simulate`: exports on success; exit code 2, one clear message, no output on
bad input."""

from __future__ import annotations

import json

import pytest

from dpflex.cli import main
from dpflex.core.fleet_gen import generate_fleet
from dpflex.io.fleet_csv import fleet_to_csv
from dpflex.io.profile_csv import profile_to_csv
from dpflex.scenarios.measured import measured_profile

RUN_FILES = {"fleet.csv", "profile.csv", "timeseries.csv", "buildings.csv", "forecasts.csv",
             "manifest.json"}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("inputs")
    fleet = folder / "fleet.csv"
    profile = folder / "profile.csv"
    fleet.write_text(fleet_to_csv(generate_fleet(6, seed=3)))
    mp = measured_profile(days=1, t_step_min=60, n_buildings=6, start="07-11")
    profile.write_text(profile_to_csv(mp.profile))
    return fleet, profile


def _args(inputs, out, *extra):
    fleet, profile = inputs
    return ["simulate", "--fleet", str(fleet), "--profile", str(profile), "--epsilon", "0.5",
            "--sensitivity-kw", "3", "--out", str(out), "--quiet", *extra]


def test_simulate_writes_the_five_files_and_prints_a_summary(inputs, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(_args(inputs, out, "--seed", "1", "--time-limit-s", "0.05")) == 0
    assert {p.name for p in out.iterdir()} == RUN_FILES
    summary = json.loads(capsys.readouterr().out)
    assert summary["epsilon_run_pure"] == pytest.approx(12.0)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["control"]["controller"] == "miqp"
    assert manifest["data"]["fleet"]["sha256"]
    # running again into the same folder replaces the previous run
    assert main(_args(inputs, out, "--controller", "greedy")) == 0
    assert json.loads((out / "manifest.json").read_text())["control"]["controller"] == "greedy"


def _expect_exit_2(argv, capsys, *needles):
    with pytest.raises(SystemExit) as exc:
        code = main(argv)
        raise SystemExit(code)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    for needle in needles:
        assert needle in err, err
    return err


@pytest.mark.parametrize(
    ("extra", "needles"),
    [
        (["--epsilon", "0"], ["epsilon"]),
        (["--epsilon", "-1"], ["epsilon"]),
        (["--epsilon", "nan"], ["epsilon"]),
        (["--epsilon", "1e-300"], ["epsilon"]),
        (["--epsilon", "5e-324"], ["epsilon"]),
        (["--epsilon", "1e154"], ["epsilon"]),
        (["--sensitivity-kw", "1e300"], ["sensitivity_kw"]),
        (["--epsilon", "1e-6", "--sensitivity-kw", "1e6"], ["epsilon", "noise scale"]),
        (["--mechanism", "gaussian", "--delta", "5e-324"], ["delta"]),
        (["--sensitivity-kw", "0"], ["sensitivity_kw"]),
        (["--mechanism", "gaussian"], ["delta"]),
        (["--mechanism", "gaussian", "--delta", "1.5"], ["delta"]),
        (["--mechanism", "gaussian", "--delta", "0"], ["delta"]),
        (["--mechanism", "cauchy"], ["--mechanism"]),
        (["--controller", "pid"], ["--controller"]),
        (["--horizon-steps", "0"], ["horizon_steps"]),
        (["--horizon-steps", "two"], ["--horizon-steps"]),
        (["--time-limit-s", "-1"], ["solve_time_limit_s"]),
        (["--min-on-minutes", "241"], ["min_on_minutes_default"]),
        (["--min-off-minutes", "-5"], ["min_off_minutes_default"]),
        (["--steps", "1"], ["--steps"]),
        (["--seed", "-3"], ["seed"]),
    ],
)
def test_it_rejects_bad_options_with_exit_2_and_writes_nothing(inputs, tmp_path, capsys, extra,
                                                               needles):
    out = tmp_path / "run"
    _expect_exit_2(_args(inputs, out, *extra), capsys, *needles)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_it_rejects_a_bad_fleet_naming_file_row_and_column(inputs, tmp_path, capsys):
    fleet, profile = inputs
    lines = fleet.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[3].split(",")
    cells[header.index("cop")] = "-2.5"
    lines[3] = ",".join(cells)
    bad = tmp_path / "bad_fleet.csv"
    bad.write_text("\n".join(lines) + "\n")
    out = tmp_path / "run"
    err = _expect_exit_2(_args((bad, profile), out), capsys, "bad_fleet.csv", "row 3", "'cop'")
    assert err.count("\n") == 1  # one message
    assert not out.exists()


def test_it_rejects_a_profile_with_a_gap_naming_the_row(inputs, tmp_path, capsys):
    fleet, profile = inputs
    lines = profile.read_text().splitlines()
    del lines[5]
    bad = tmp_path / "gappy.csv"
    bad.write_text("\n".join(lines) + "\n")
    out = tmp_path / "run"
    _expect_exit_2(_args((fleet, bad), out), capsys, "gappy.csv", "row 5", "'timestamp'")
    assert not out.exists()


@pytest.mark.parametrize(("column", "value", "needle"), [
    ("temp_outdoor_c", "1e308", "out of range"), ("pv_kw", "1e308", "out of range"),
])
def test_it_rejects_a_physically_impossible_profile_with_exit_2(inputs, tmp_path, capsys,
                                                               column, value, needle):
    fleet, profile = inputs
    lines = profile.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[4].split(",")
    cells[header.index(column)] = value
    lines[4] = ",".join(cells)
    bad = tmp_path / "absurd.csv"
    bad.write_text("\n".join(lines) + "\n")
    out = tmp_path / "run"
    _expect_exit_2(_args((fleet, bad), out), capsys, "absurd.csv", "row 4", f"'{column}'",
                   needle)
    assert not out.exists()


@pytest.mark.parametrize("second", ["2016-07-11T00:00:00.000001-05:00",
                                    "2017-07-11T00:00:00-05:00"], ids=["1us", "1year"])
def test_it_rejects_a_step_outside_1_min_to_1_h_with_exit_2(inputs, tmp_path, capsys, second):
    fleet, profile = inputs
    lines = profile.read_text().splitlines()
    cells = lines[2].split(",")
    cells[0] = second
    lines[2] = ",".join(cells)
    bad = tmp_path / "steps.csv"
    bad.write_text("\n".join(lines) + "\n")
    out = tmp_path / "run"
    _expect_exit_2(_args((fleet, bad), out), capsys, "steps.csv", "row 2", "step length",
                   "between 1 min and 1 h")
    assert not out.exists()


def test_it_rejects_missing_files_and_missing_options(inputs, tmp_path, capsys):
    fleet, profile = inputs
    _expect_exit_2(_args((tmp_path / "nope.csv", profile), tmp_path / "r"), capsys,
                   "--fleet", "nope.csv")
    _expect_exit_2(["simulate", "--fleet", str(fleet), "--out", str(tmp_path / "r")], capsys,
                   "--profile", "--epsilon", "--sensitivity-kw")
    assert list(tmp_path.iterdir()) == []


def test_it_refuses_to_overwrite_a_folder_that_is_not_a_run(inputs, tmp_path, capsys):
    out = tmp_path / "precious"
    out.mkdir()
    (out / "thesis.tex").write_text("keep me")
    _expect_exit_2(_args(inputs, out), capsys, "--out")
    assert (out / "thesis.tex").read_text() == "keep me"


def _forecast_file(profile_csv, path, *, bad_row=None):
    """Forecasts issued at each step start for it and the next step: 0.9 x the profile's
    PV. ``bad_row`` (1-based data row) gets a negative pv_kw."""
    import pandas as pd

    p = pd.read_csv(profile_csv)
    lines = ["issued_at,timestamp,pv_kw,temp_outdoor_c"]
    for k in range(len(p)):
        for h in (0, 1):
            if k + h < len(p):
                lines.append(f"{p.timestamp[k]},{p.timestamp[k + h]},"
                             f"{float(0.9 * p.pv_kw[k + h])!r},{float(p.temp_outdoor_c[k + h])!r}")
    if bad_row is not None:
        cells = lines[bad_row].split(",")
        cells[2] = "-4"
        lines[bad_row] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    return path


def test_simulate_with_uploaded_forecasts_exports_what_the_controller_knew(inputs, tmp_path,
                                                                           capsys):
    import pandas as pd

    fleet, profile = inputs
    fc = _forecast_file(profile, tmp_path / "vendor.csv")
    out = tmp_path / "run"
    assert main(_args(inputs, out, "--seed", "2", "--forecast", "uploaded", "--forecast-file",
                      str(fc), "--horizon-steps", "3")) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["forecast"]["forecaster"] == "uploaded"
    assert manifest["data"]["forecast_file"]["sha256"]
    got = pd.read_csv(out / "forecasts.csv")
    assert list(got.columns) == ["issued_at", "step", "lead_steps", "pv_forecast_kw",
                                 "temp_outdoor_forecast_c", "ghi_forecast_w_m2"]
    prof = pd.read_csv(profile)
    # leads 0 and 1 come from the file; lead 2 was not uploaded: persistence (step k - 1)
    lead = {h: got[got.lead_steps == h] for h in (0, 1, 2)}
    assert len(lead[0]) == len(prof) and len(lead[2]) == len(prof) - 2
    for h in (0, 1):
        rows = lead[h]
        assert (rows.issued_at == prof.timestamp[rows.step - h].to_numpy()).all()
        assert rows.pv_forecast_kw.to_numpy() == pytest.approx(
            0.9 * prof.pv_kw[rows.step].to_numpy(), abs=1e-9)
    later = lead[2][lead[2].step >= 3]
    assert later.pv_forecast_kw.to_numpy() == pytest.approx(
        prof.pv_kw[later.step - 3].to_numpy(), abs=1e-9)
    assert json.loads(capsys.readouterr().out)["forecast"] == "uploaded"


def test_a_bad_forecast_file_is_exit_2_naming_file_row_and_column(inputs, tmp_path, capsys):
    fleet, profile = inputs
    bad = _forecast_file(profile, tmp_path / "vendor_bad.csv", bad_row=7)
    out = tmp_path / "run"
    err = _expect_exit_2(_args(inputs, out, "--forecast", "uploaded", "--forecast-file",
                               str(bad)), capsys, "vendor_bad.csv", "row 7", "'pv_kw'")
    assert err.count("\n") == 1
    assert not out.exists()
    _expect_exit_2(_args(inputs, out, "--forecast", "uploaded"), capsys, "--forecast-file")
    _expect_exit_2(_args(inputs, out, "--forecast", "persistence", "--forecast-file", str(bad)),
                   capsys, "--forecast-file")
    _expect_exit_2(_args(inputs, out, "--forecast", "crystal-ball"), capsys, "--forecast")
    assert not out.exists()
