"""The dashboard figure builders: real traces, units in every axis title and hover."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from numpy.testing import assert_allclose

from dpflex.figures import (
    CompareRow,
    compare_figure,
    noise_density,
    noise_figure,
    profile_figure,
    solver_figure,
    temperature_figure,
    tracking_figure,
)
from dpflex.figures.live import live_tracking_figure
from dpflex.figures.style import time_axis

UNIT = re.compile(r"\[(kW|°C|s|%|1/kW|W/m²|-)\]")

HOVER_UNITS = (" kW", " °C", " s ", " %", "1/kW", "W/m²")
STAMPS = [f"2016-07-11T{h:02d}:00:00-05:00" for h in range(24)]


def _timeseries(n: int = 24, seed: int = 0) -> dict[str, list[float]]:
    rng = np.random.default_rng(seed)
    pv = np.clip(20 * np.sin(np.linspace(-1, 4, n)), 0, None)
    noise = rng.laplace(0, 6, n)
    ref = pv - noise
    fleet = np.clip(np.round(ref / 5.6) * 5.6, 0, 33.6)
    return {"pv_kw": pv.tolist(), "noise_kw": noise.tolist(), "reference_kw": ref.tolist(),
            "fleet_power_kw": fleet.tolist(), "envelope_min_kw": [5.6] * n,
            "envelope_max_kw": [28.0] * n, "tracking_error_kw": (fleet - ref).tolist()}


def _axis_titles(fig: dict) -> list[str]:
    return [v["title"]["text"] for k, v in fig["layout"].items()
            if re.fullmatch(r"[xy]axis\d*", k) and "title" in v]


def _assert_units_everywhere(fig: dict, n_axes: int) -> None:
    titles = _axis_titles(fig)
    assert len(titles) == n_axes, titles
    for title in titles:
        assert title.startswith("time (UTC") or UNIT.search(title), title
    for trace in fig["data"]:
        template = trace.get("hovertemplate", "")
        assert any(u in template for u in HOVER_UNITS), (trace.get("name"), template)


def test_tracking_figure_has_pv_reference_fleet_and_envelope_band_in_kw() -> None:
    ts = _timeseries()
    fig = tracking_figure(STAMPS, ts)
    names = [t["name"] for t in fig["data"]]
    assert names[:2] == ["flexibility envelope (lower)", "flexibility envelope"]
    assert fig["data"][1]["fill"] == "tonexty"
    assert any(n.startswith("PV") for n in names)
    assert any(n.startswith("reference") for n in names)
    assert "fleet power" in names
    pv = next(t for t in fig["data"] if t["name"].startswith("PV"))
    assert_allclose(pv["y"], np.round(ts["pv_kw"], 4))
    assert len(pv["x"]) == 24 and pv["x"][0] == "2016-07-11 05:00:00"
    _assert_units_everywhere(fig, 2)
    assert "power [kW]" in _axis_titles(fig)
    assert "time (UTC)" in _axis_titles(fig)
    json.dumps(fig, allow_nan=False)  # plain JSON, no numpy, no NaN


def test_the_live_chart_and_the_run_tracking_figure_draw_the_same_traces() -> None:
    """One trace builder: the live tracking of a running run shows PV, the reference and
    the fleet power as the run's tracking figure does (names, colours, units, values;
    missing values as gaps), without the envelope band."""
    ts: dict[str, list] = _timeseries()
    ts["pv_kw"][3], ts["fleet_power_kw"][5], ts["reference_kw"][7] = None, math.nan, math.inf
    run = tracking_figure(STAMPS, ts)
    live = live_tracking_figure(STAMPS, ts["reference_kw"], ts["fleet_power_kw"], ts["pv_kw"],
                                step=24, steps=30)
    lines = [t for t in run["data"] if not t["name"].startswith("flexibility envelope")]
    assert [t["name"] for t in lines] == [
        "PV P_PV", "reference P_NetPV = P_PV − noise", "fleet power"]
    assert live["data"] == lines
    assert [t["y"][i] for t, i in zip(lines, (3, 7, 5), strict=True)] == [None] * 3
    assert live["layout"]["yaxis"]["title"]["text"] == "power [kW]"


def test_the_live_chart_says_tracking_so_far_only_while_the_run_is_active() -> None:
    """A cancelled or failed run's live chart is all the tracking there will be: its title
    says where it stopped, not "so far"."""
    ts = _timeseries()

    def title(status: str, step: int = 7) -> str:
        fig = live_tracking_figure(STAMPS[:step], ts["reference_kw"][:step],
                                   ts["fleet_power_kw"][:step], ts["pv_kw"][:step],
                                   step=step, steps=24, status=status)
        return str(fig["layout"]["title"]["text"])

    assert title("running") == title("queued") == "Tracking so far: step 7 of 24"
    assert title("cancelled") == "Tracking until it was cancelled at step 7 of 24"
    assert title("failed") == "Tracking until it failed at step 7 of 24"
    assert title("succeeded", 24) == "Tracking of all 24 steps"


def test_small_fleet_temperature_figure_draws_every_building_over_the_comfort_band() -> None:
    temps = 23 + 0.3 * np.random.default_rng(1).standard_normal((24, 4))
    fig = temperature_figure(STAMPS, temps, ["a", "b", "c", "d"], np.full(4, 22.5),
                             np.full(4, 23.5))
    names = [t["name"] for t in fig["data"]]
    assert names[1] == "comfort band 22.5–23.5 °C"
    assert fig["data"][0]["y"][0] == 22.5 and fig["data"][1]["y"][0] == 23.5
    assert names[2:] == ["a", "b", "c", "d"]
    assert_allclose(fig["data"][3]["y"], np.round(temps[:, 1], 4))
    assert "indoor temperature [°C]" in _axis_titles(fig)
    _assert_units_everywhere(fig, 2)


def test_large_fleet_temperature_figure_is_percentile_bands_plus_few_samples() -> None:
    rng = np.random.default_rng(2)
    temps = 23 + 0.4 * rng.standard_normal((24, 1000))
    temps[:, 17] += 3.0  # the hottest building is one of the samples
    ids = [f"B{j:04d}" for j in range(1000)]
    fig = temperature_figure(STAMPS, temps, ids, np.full(1000, 22.5), np.full(1000, 23.5))
    assert len(fig["data"]) <= 2 + 4 + 1 + 3  # band, 2 percentile bands, median, 3 samples
    names = [t["name"] for t in fig["data"]]
    assert "5–95 % of buildings" in names and "25–75 % of buildings" in names
    median = fig["data"][names.index("median")]
    assert_allclose(median["y"], np.round(np.median(temps, axis=1), 4))
    samples = [n for n in names if n.startswith("building ")]
    assert len(samples) == 3 and "building B0017" in samples
    assert len(json.dumps(fig)) < 60_000


def test_the_temperature_title_counts_one_building_in_the_singular() -> None:
    one = temperature_figure(STAMPS, np.full((24, 1), 23.0), ["a"], None, None)
    assert one["layout"]["title"]["text"] == "Indoor temperatures of 1 building"
    two = temperature_figure(STAMPS, np.full((24, 2), 23.0), ["a", "b"], None, None)
    assert two["layout"]["title"]["text"] == "Indoor temperatures of 2 buildings"


def test_temperature_figure_without_a_band_when_the_fleet_is_gone() -> None:
    fig = temperature_figure(STAMPS, np.full((24, 2), 23.0), ["a", "b"], None, None)
    assert [t["name"] for t in fig["data"]] == ["a", "b"]


def test_heterogeneous_bands_are_shown_as_their_median_and_said_so() -> None:
    fig = temperature_figure(STAMPS, np.full((24, 3), 23.0), ["a", "b", "c"],
                             np.array([22.0, 22.5, 23.0]), np.array([23.0, 23.5, 24.0]))
    assert fig["data"][1]["name"] == "comfort band (median of buildings) 22.5–23.5 °C"


@pytest.mark.parametrize("mechanism", ["laplace", "gaussian"])
def test_noise_density_integrates_to_one(mechanism: str) -> None:
    x = np.linspace(-200, 200, 400_001)
    assert_allclose(np.trapezoid(noise_density(x, mechanism, 7.5), x), 1.0, rtol=1e-6)


def test_laplace_density_is_the_textbook_formula() -> None:
    assert_allclose(noise_density([0.0, 3.0], "laplace", 3.0),
                    [1 / 6, math.exp(-1) / 6])


def test_noise_figure_overlays_the_theoretical_laplace_density_on_a_density_histogram() -> None:
    rng = np.random.default_rng(3)
    n, b = 2000, 6.0
    noise = rng.laplace(0, b, n)
    ts = {"noise_kw": noise.tolist(), "pv_kw": [10.0] * n,
          "fleet_power_kw": (10.0 - noise + rng.normal(0, 1, n)).tolist()}
    fig = noise_figure(["2016-07-11T00:00:00-05:00"] * n, ts, mechanism="laplace",
                       scale_kw=b)
    by_name = {t["name"]: t for t in fig["data"]}
    hist = by_name["histogram of 2000 draws"]
    assert hist["type"] == "bar"
    area = float(np.sum(hist["y"]) * hist["width"])
    assert_allclose(area, 1.0, rtol=1e-3)  # a density, comparable to the curve
    curve = by_name["theoretical Laplace density (b = 6 kW)"]
    assert_allclose(max(curve["y"]), 1 / (2 * b), rtol=1e-3)
    # the histogram agrees with the density where most of the mass is
    centers = np.array(hist["x"])
    expected = noise_density(centers, "laplace", b)
    core = np.abs(centers) < 2 * b
    assert np.max(np.abs(np.array(hist["y"])[core] - expected[core])) < 0.02
    assert "sampled noise P_DPPV" in by_name
    assert "realised noise P_PV − fleet power" in by_name
    titles = _axis_titles(fig)
    assert {"noise [kW]", "density [1/kW]"} <= set(titles)
    _assert_units_everywhere(fig, 4)


def test_solver_figure_shows_time_and_gap_per_step_with_status() -> None:
    solver = {"status": ["optimal", "time_limit", "optimal"], "wall_s": [0.01, 1.05, 0.02],
              "objective": [1.0, 2.0, 3.0], "best_bound": [1.0, 1.9, 3.0],
              "gap": [0.0, 0.05, None], "scip_ran": [False, True, True],
              "scip_improved": [False, True, False], "scip_certified": [False, False, True]}
    fig = solver_figure(STAMPS[:3], solver, solve_time_limit_s=0.25, step_work_limit=200_000_000,
                        scip_work_limit=5000)
    step, limit, gap, gap_abs = fig["data"]
    assert step["y"] == [0.01, 1.05, 0.02]
    assert step["customdata"] == [
        "optimal; SCIP not needed", "time_limit; SCIP improved the plan, did not certify it",
        "optimal; SCIP kept the heuristics' plan, certified it"]
    assert limit["y"] == [0.25, 0.25] and "binds SCIP only" in limit["name"]
    assert gap["y"] == [0.0, 5.0, None]  # percent
    assert gap_abs["y"] == pytest.approx([0.0, 0.1, 0.0])  # objective - bound
    title = fig["layout"]["title"]["text"]
    assert title == ("Solver telemetry<br>heuristics: ≤ 2e8 evaluations per step"
                     "<br>SCIP: ≤ 5000 nodes × sequences per step"
                     "<br>SCIP clock cap: 0.25 s per step")
    # the top margin holds the four lines and the first panel's title; hung one line
    # below the top (Plotly draws a title of several lines a line too high)
    assert fig["layout"]["margin"]["t"] >= 4 * 20 + 2 * 24
    assert fig["layout"]["title"]["pad"]["t"] >= 20
    assert {"step time [s]", "gap [%]", "gap [objective units]"} <= set(_axis_titles(fig))
    assert not fig["layout"].get("annotations", [])[3:]  # only the three subplot titles
    assert all(t["type"] == "scatter" for t in fig["data"])  # no bar widens the time axis


def test_the_solver_time_axis_ends_where_the_other_figures_end() -> None:
    solver = {"status": ["optimal"] * 24, "wall_s": [0.1] * 24, "objective": [1.0] * 24,
              "best_bound": [1.0] * 24, "gap": [0.0] * 24}
    fig = solver_figure(STAMPS, solver, solve_time_limit_s=0.25)
    last = tracking_figure(STAMPS, _timeseries())["data"][2]["x"][-1]
    for axis in ("xaxis", "xaxis2", "xaxis3"):
        assert fig["layout"][axis]["range"] == [fig["data"][0]["x"][0], last]


def test_solver_figure_says_why_a_heuristic_run_has_no_gap() -> None:
    solver = {"status": ["heuristic"] * 3, "wall_s": [1e-4] * 3, "gap": [None] * 3}
    fig = solver_figure(STAMPS[:3], solver)
    texts = [a["text"] for a in fig["layout"]["annotations"]]
    assert any("no optimality gap" in t for t in texts)


def test_profile_figure_has_pv_outdoor_temperature_and_irradiance_with_units() -> None:
    fig = profile_figure(STAMPS, np.linspace(0, 10, 24), np.full(24, 25.0),
                         np.linspace(0, 900, 24), base_load_kw=np.ones(24))
    names = [t["name"] for t in fig["data"]]
    assert names == ["PV", "base load", "outdoor temperature", "irradiance (GHI)"]
    assert {"PV [kW]", "T outdoor [°C]", "GHI [W/m²]"} <= set(_axis_titles(fig))
    _assert_units_everywhere(fig, 4)


def test_compare_figure_plots_rmse_and_noise_scale_against_log_epsilon() -> None:
    rows = [CompareRow(3, 1.0, 3.0, 2.0, 1.5, "laplace", "miqp"),
            CompareRow(1, 0.1, 30.0, 12.0, 4.0, "laplace", "miqp"),
            CompareRow(2, 0.5, 6.0, 4.0, None, "laplace", "miqp")]
    fig = compare_figure(rows)
    rmse, inside, scale = fig["data"]
    assert rmse["x"] == [0.1, 0.5, 1.0] and rmse["y"] == [12.0, 4.0, 2.0]
    assert inside["y"] == [4.0, None, 1.5]
    assert scale["y"] == [30.0, 6.0, 3.0]
    assert rmse["customdata"][0] == "run 1 (laplace, miqp)"
    assert fig["layout"]["title"]["text"] == "Comparison of 3 runs"
    assert compare_figure(rows[:1])["layout"]["title"]["text"] == "Comparison of 1 run"
    assert fig["layout"]["xaxis"]["type"] == "log"
    assert {"tracking RMSE [kW]", "noise scale [kW]", "epsilon per step [-] (log scale)"} <= set(
        _axis_titles(fig))


def test_forecast_figure_shows_actual_leads_0_and_last_error_by_lead_and_the_oracle() -> None:
    from dpflex.figures.forecast import forecast_figure

    pv = [0.0, 2.0, 4.0, 6.0, 4.0, 2.0]
    # issued at step k for k + h (h = 0, 1, 2); None past the end
    fc = [[1.0, 3.0, 5.0], [2.5, 4.5, 5.5], [3.0, 5.0, 5.0], [6.5, 3.5, None],
          [4.0, None, None], [1.0, None, None]]
    fig = forecast_figure(STAMPS[:6], pv, fc, forecaster="ml",
                          value_of_information={"perfect_rmse_all_kw": 9.5}, rmse_all_kw=10.0)
    names = [t["name"] for t in fig["data"]]
    assert names[:3] == ["PV actual", "forecast, lead 0", "forecast, lead 2 (horizon end)"]
    by_name = {t["name"]: t for t in fig["data"]}
    assert by_name["forecast, lead 0"]["y"] == [1.0, 2.5, 3.0, 6.5, 4.0, 1.0]
    # the lead-2 forecast issued at k is drawn at its target k + 2
    assert by_name["forecast, lead 2 (horizon end)"]["y"] == [None, None, 5.0, 5.5, 5.0, None]
    # MAE by lead on the origins where persistence exists (k >= 1): lead 0
    # |2.5-2|, |3-4|, |6.5-6|, |4-4|, |1-2|; persistence |0-2|, |2-4|, |4-6|, |6-4|, |4-2|
    assert_allclose(by_name["MAE ml"]["y"][0], (0.5 + 1 + 0.5 + 0 + 1) / 5, rtol=1e-9)
    assert_allclose(by_name["MAE persistence"]["y"][0], 2.0, rtol=1e-9)
    assert by_name["MAE persistence"]["x"] == [0, 1, 2]
    assert by_name["tracking RMSE, all steps"]["x"] == ["ml", "perfect"]
    assert by_name["tracking RMSE, all steps"]["y"] == [10.0, 9.5]
    titles = _axis_titles(fig)
    assert titles[0].startswith("time (UTC") and set(titles[1:]) == {
        "PV [kW]", "lead [steps]", "MAE [kW]", "tracking RMSE [kW]"}
    for trace in fig["data"]:
        assert " kW" in trace["hovertemplate"], trace["name"]
    oracle = forecast_figure(STAMPS[:6], pv, [[v] for v in pv], forecaster="perfect")
    assert "oracle" in json.dumps(oracle["layout"]["title"])
    assert "not measured" in json.dumps(oracle["layout"].get("annotations", []))


def test_compare_draws_one_trace_per_controller_and_forecaster_never_joining_them() -> None:
    rows = [CompareRow(1, 0.1, 30.0, 12.0, 4.0, "laplace", "miqp"),
            CompareRow(2, 0.5, 6.0, 4.0, 2.0, "laplace", "greedy"),
            CompareRow(3, 1.0, 3.0, 2.0, 1.5, "laplace", "miqp"),
            CompareRow(4, 1.0, 3.0, 2.5, 1.0, "laplace", "miqp", forecaster="persistence")]
    fig = compare_figure(rows)
    rmse = {t["name"]: t for t in fig["data"] if t["name"].startswith("RMSE, all steps")}
    assert set(rmse) == {"RMSE, all steps · greedy", "RMSE, all steps · miqp",
                         "RMSE, all steps · miqp + persistence"}
    assert rmse["RMSE, all steps · miqp"]["x"] == [0.1, 1.0]
    assert rmse["RMSE, all steps · greedy"]["x"] == [0.5]
    assert rmse["RMSE, all steps · miqp + persistence"]["y"] == [2.5]
    assert len(fig["data"]) == 3 * 3


def test_compare_log_axes_label_the_epsilons_plainly() -> None:
    rows = [CompareRow(i, e, 3 / e, 1.0, 1.0, "laplace", "miqp")
            for i, e in enumerate([0.05, 0.1, 0.2, 0.5, 1.0], start=1)]
    fig = compare_figure(rows)
    for axis in ("xaxis", "xaxis2"):
        assert fig["layout"][axis]["tickvals"] == [0.05, 0.1, 0.2, 0.5, 1.0]
        assert fig["layout"][axis]["ticktext"] == ["0.05", "0.1", "0.2", "0.5", "1"]
    many = [CompareRow(i, 0.01 * i, 1.0, 1.0, 1.0, "laplace", "miqp") for i in range(1, 31)]
    ticks = compare_figure(many)["layout"]["xaxis"]["ticktext"]
    assert ticks == ["0.01", "0.02", "0.05", "0.1", "0.2"]


def test_time_axis_shows_every_time_in_utc_and_says_so() -> None:
    x, title = time_axis(["2016-07-11T10:00:00+02:00", "2016-07-11T11:00:00-05:00",
                          "2016-07-11T12:00:00"])
    assert x == ["2016-07-11 08:00:00", "2016-07-11 16:00:00", "2016-07-11 12:00:00"]
    assert title == "time (UTC)"
