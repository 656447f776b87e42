"""A run end to end on measured data: exports, physics, identities, unseen scenarios."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from dpflex.core.control import SolveStatus
from dpflex.core.controllers import ControlSpec
from dpflex.core.fleet_gen import generate_fleet
from dpflex.core.privacy import PrivacySpec
from dpflex.io.run_export import write_run_dir
from dpflex.scenarios.measured import measured_profile
from dpflex.services.run_execution import execute_run

FAST_MIQP = ControlSpec(solve_time_limit_s=0.05)


def resimulate(fleet_csv, profile_csv, buildings_csv):
    """The thermal model (docs/model.md), written out again from the exported files alone."""
    fl = pd.read_csv(fleet_csv, dtype={"building_id": str}).set_index("building_id")
    pr = pd.read_csv(profile_csv)
    bl = pd.read_csv(buildings_csv, dtype={"building_id": str})
    t = pd.to_datetime(pr.timestamp, utc=True)
    dt_h = (t.iloc[1] - t.iloc[0]).total_seconds() / 3600
    u = bl.pivot(index="step", columns="building_id", values="hvac_on")[fl.index].to_numpy()
    temp = bl.pivot(index="step", columns="building_id", values="temp_indoor_c")[fl.index]
    temp = temp.to_numpy()
    r, c = fl.thermal_resistance_c_per_kw.to_numpy(), fl.thermal_capacitance_kwh_per_c.to_numpy()
    a = np.exp(-dt_h / (r * c))
    q = fl.solar_aperture_m2.to_numpy()[None, :] * pr.ghi_w_m2.to_numpy()[:, None] / 1000
    q = q + fl.internal_gain_kw.to_numpy()[None, :]
    cool = (fl.cop * fl.hvac_power_kw).to_numpy()
    t_out = pr.temp_outdoor_c.to_numpy()[:, None]
    predicted = a * temp[:-1] + (1 - a) * (t_out[: len(temp) - 1] + r * (q[: len(temp) - 1]
                                                                        - u[:-1] * cool))
    return fl, u, temp, predicted


def _check_exports(out, fleet, profile):
    fl, u, temp, predicted = resimulate(out / "fleet.csv", out / "profile.csv",
                                        out / "buildings.csv")
    np.testing.assert_allclose(predicted, temp[1:], rtol=0, atol=1e-6)
    np.testing.assert_allclose(temp[0], fleet.temp_initial_c, rtol=0, atol=1e-9)
    ts = pd.read_csv(out / "timeseries.csv")
    assert list(ts.columns) == ["timestamp", "step", "pv_kw", "noise_kw", "reference_kw",
                                "fleet_power_kw", "envelope_min_kw", "envelope_max_kw",
                                "tracking_error_kw"]
    assert len(ts) == profile.steps
    np.testing.assert_allclose(ts.fleet_power_kw, u @ fl.hvac_power_kw.to_numpy(), atol=1e-9)
    np.testing.assert_allclose(ts.reference_kw, ts.pv_kw - ts.noise_kw, atol=1e-9)
    np.testing.assert_allclose(ts.tracking_error_kw, ts.fleet_power_kw - ts.reference_kw,
                               atol=1e-9)
    np.testing.assert_allclose(ts.pv_kw, profile.pv_kw, atol=1e-9)
    assert (ts.envelope_min_kw <= ts.envelope_max_kw).all()
    return ts, json.loads((out / "manifest.json").read_text())


def test_exports_resimulate_to_1e6_and_satisfy_the_domain_identities(tmp_path):
    mp = measured_profile(days=1, t_step_min=15, n_buildings=12, start="07-11")
    fleet = generate_fleet(12, seed=11)
    out = write_run_dir(
        execute_run(fleet, mp.profile, PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=5),
                    FAST_MIQP, data={"profile": mp.manifest}),
        tmp_path / "run",
    )
    ts, manifest = _check_exports(out, fleet, mp.profile)
    p = manifest["privacy"]
    assert p["seeded"] is True and "not private" in p["library"]
    assert p["scale_kw"] == pytest.approx(6.0)
    acc = p["accounting"]
    assert acc["epsilon_per_step"] == 0.5
    assert acc["epsilon_per_hour"] == pytest.approx(2.0)
    assert acc["epsilon_per_day"] == pytest.approx(48.0)
    assert acc["epsilon_run_pure"] == pytest.approx(48.0)
    assert 0 < acc["epsilon_run_approx"] < acc["epsilon_run_pure"]
    assert acc["delta_run_approx"] == 1e-6
    for key in ("control", "data", "metrics", "versions"):
        assert manifest[key]
    assert manifest["control"]["controller"] == "miqp"
    assert manifest["control"]["horizon_steps"] == 6
    assert manifest["data"]["profile"]["t_step_min"] == 15
    assert manifest["metrics"]["rmse_all_kw"] == pytest.approx(
        math.sqrt(float(np.mean(ts.tracking_error_kw**2))))


def test_default_run_is_unseeded_opendp_and_its_noise_is_not_reproduced(tmp_path):
    mp = measured_profile(days=1, t_step_min=60, n_buildings=5, start="07-11")
    fleet = generate_fleet(5, seed=1)
    spec = PrivacySpec(epsilon=0.1, sensitivity_kw=3.0)
    runs = [execute_run(fleet, mp.profile, spec, ControlSpec(controller="greedy"))
            for _ in range(2)]
    assert all(not r.release.seeded and "opendp" in r.release.library for r in runs)
    assert not np.array_equal(runs[0].release.noise_kw, runs[1].release.noise_kw)


def test_gaussian_run_reports_delta_and_a_finite_whole_run_figure(tmp_path):
    mp = measured_profile(days=1, t_step_min=60, n_buildings=5, start="07-11")
    out = execute_run(generate_fleet(5, seed=2), mp.profile,
                      PrivacySpec(mechanism="gaussian", epsilon=1.0, delta=1e-6,
                                  sensitivity_kw=3.0, seed=1), ControlSpec(controller="greedy"))
    p = out.manifest["privacy"]
    assert p["mechanism"] == "gaussian" and p["delta"] == 1e-6
    assert p["accounting"]["epsilon_run_pure"] is None
    assert math.isfinite(p["accounting"]["epsilon_run_approx"])
    json.dumps(out.manifest, allow_nan=False)


# Scenarios the controller was not tuned on: other step lengths, sizes, seasons and sites.
UNSEEN = [
    pytest.param({"t_step_min": 15, "days": 2, "start": "08-05"}, 20, id="15min-august-20bldg"),
    pytest.param({"t_step_min": 60, "days": 3, "start": "09-01"}, 40, id="1h-september-40bldg"),
    pytest.param({"t_step_min": 30, "days": 1, "start": "01-15", "pv_source": "pvlib_model"},
                 8, id="30min-january-8bldg"),
    pytest.param({"t_step_min": 15, "days": 1, "start": "07-20", "weather_site": "miami",
                  "pv_source": "pvlib_model"}, 15, id="15min-miami-15bldg"),
    pytest.param({"t_step_min": 10, "days": 1, "start": "07-25", "weather_site": "golden"},
                 30, id="10min-golden-30bldg"),
]


@pytest.mark.parametrize(("kwargs", "n"), UNSEEN)
def test_it_works_on_scenarios_it_was_not_tuned_on(tmp_path, kwargs, n):
    mp = measured_profile(n_buildings=n, **kwargs)
    fleet = generate_fleet(n, seed=n)
    privacy = PrivacySpec(epsilon=0.2, sensitivity_kw=3.0, seed=n)
    # the product's default forecaster (realistic), and the paper's oracle on the same noise
    miqp = execute_run(fleet, mp.profile, privacy, FAST_MIQP)
    assert miqp.control.forecast != "perfect"
    oracle = execute_run(fleet, mp.profile, privacy, replace(FAST_MIQP, forecast="perfect"))
    greedy = execute_run(fleet, mp.profile, privacy, ControlSpec(controller="greedy"))
    np.testing.assert_array_equal(miqp.release.noise_kw, greedy.release.noise_kw)
    _check_exports(write_run_dir(miqp, tmp_path / "run"), fleet, mp.profile)
    # with the actual future known, control never pushes a unit out of its band when the
    # other choice kept it inside
    assert oracle.metrics.avoidable_violation_degh == 0.0
    if kwargs["t_step_min"] <= 30:  # an ON hour drops 1.4 °C: more than the 1 °C band
        assert oracle.metrics.control_caused_violation_degh == 0.0
        # with forecasts, what control causes stays within the 0.05 °C·h per
        # building-day
        days = mp.profile.steps * mp.profile.t_step_h / 24.0
        assert miqp.metrics.control_caused_violation_degh <= 0.05 * n * days
    assert miqp.metrics.avoidable_violation_degh <= miqp.metrics.control_caused_violation_degh
    # looking ahead never tracks worse overall than the priority stack on the same reference
    assert oracle.metrics.rmse_all_kw <= greedy.metrics.rmse_all_kw * 1.02 + 1e-6
    # every step's record says what was proven: OPTIMAL within the gap tolerance, TIME_LIMIT
    # or WORK_LIMIT (what ended the solve) beyond it, and the run's gap and status figures
    # are those of its steps
    stats = miqp.result.step_stats
    for s in stats:
        assert s.best_bound <= s.objective + 1e-9 * max(1.0, s.objective)
        if s.status == SolveStatus.OPTIMAL:
            assert s.gap <= FAST_MIQP.mip_gap + 1e-9, s
        else:
            assert s.status in (SolveStatus.TIME_LIMIT, SolveStatus.WORK_LIMIT), s
            assert s.gap > FAST_MIQP.mip_gap, s
    gaps = np.array([s.gap for s in stats])
    assert miqp.metrics.gap_median == pytest.approx(float(np.median(gaps)), abs=1e-12)
    assert miqp.metrics.gap_max == pytest.approx(float(gaps.max()), abs=1e-12)
    assert (miqp.metrics.steps_optimal + miqp.metrics.steps_time_limit
            + miqp.metrics.steps_work_limit) == len(stats)
    assert miqp.metrics.steps_optimal == sum(s.status == SolveStatus.OPTIMAL for s in stats)


def test_the_value_of_information_is_the_same_run_with_perfect_forecasts(tmp_path):
    mp = measured_profile(days=1, t_step_min=30, n_buildings=8, start="07-11")
    fleet = generate_fleet(8, seed=8)
    privacy = PrivacySpec(epsilon=0.5, sensitivity_kw=3.0, seed=8)
    spec = ControlSpec(controller="greedy", forecast="persistence", value_of_information=True)
    run = execute_run(fleet, mp.profile, privacy, spec)
    oracle = execute_run(fleet, mp.profile, privacy, replace(spec, forecast="perfect",
                                                             value_of_information=False))
    voi = run.manifest["forecast"]["value_of_information"]
    assert voi["perfect_rmse_all_kw"] == oracle.metrics.rmse_all_kw
    assert voi["rmse_all_increase_kw"] == pytest.approx(
        run.metrics.rmse_all_kw - oracle.metrics.rmse_all_kw, abs=1e-12)
    assert run.manifest["forecast"]["label"].startswith("persistence: realistic")
    assert oracle.manifest["forecast"]["label"].startswith("perfect: the paper's oracle")
    assert oracle.manifest["forecast"]["value_of_information"] is None
    lead0 = run.manifest["forecast"]["error_by_lead"][0]
    assert lead0["skill"] == 0.0 and lead0["mae_kw"] > 0  # persistence against itself
    off = execute_run(fleet, mp.profile, privacy, replace(spec, value_of_information=False))
    assert off.manifest["forecast"]["value_of_information"] is None
    assert off.metrics.rmse_all_kw == run.metrics.rmse_all_kw
