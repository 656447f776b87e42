"""``dpflex bench --forecast``: realistic forecasters against the paper's oracle.

On the paper's case (Greensboro July weather with measured SERF PV, 100 buildings,
10-min steps) and three scenarios it was not tuned on (NREL SERF in Golden CO with its own
weather, 15-min steps, August; the Greensboro weather with SERF PV at 30-min steps in
September; Miami's weather with PV modelled from its own irradiance, 60-min steps, April),
each with a week of measured history before the run: for every forecaster,
forecast skill by lead, tracking RMSE against the actual reference (all steps and inside
the envelope), control-caused and forecast-caused violations per building-day and wall
time, for the MIQP and the greedy controller on the same seeded noise; ``perfect`` is the
paper's oracle. ``--baseline-src DIR`` also times the paper case's closed loop with an
older checkout (main before the forecasts: ``git archive d446376 | tar -x -C DIR``) and
with this code, interleaved rounds of subprocesses, medians of wall and CPU time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from dpflex.core.closed_loop import simulate_closed_loop
from dpflex.core.controllers import ControlSpec
from dpflex.core.fleet import Fleet
from dpflex.core.fleet_gen import generate_fleet
from dpflex.core.forecast import REALISTIC_FORECASTERS, build_forecaster, forecast_error_by_lead
from dpflex.core.metrics import run_metrics
from dpflex.core.privacy import PrivacySpec, release_reference_kw
from dpflex.core.profile import Profile
from dpflex.scenarios.demo import demo_scenario
from dpflex.scenarios.measured import measured_profile

NOISE_SEED = 20180
BENCH_FORECASTERS = ("perfect", *(f for f in REALISTIC_FORECASTERS if f != "uploaded"))


@dataclass(frozen=True)
class Scenario:
    name: str
    fleet: Fleet
    history: Profile | None
    run: Profile
    epsilon: float
    sensitivity_kw: float
    note: str


def _split(p: Profile, history_steps: int) -> tuple[Profile, Profile]:
    def part(sl: slice) -> Profile:
        return Profile(p.timestamp[sl], p.pv_kw[sl], p.temp_outdoor_c[sl], p.ghi_w_m2[sl],
                       p.t_step_h)

    return part(slice(0, history_steps)), part(slice(history_steps, None))


def scenarios(history_days: int = 7) -> list[Scenario]:
    demo = demo_scenario()
    # the paper's days (July 10-12) with the week before them as history
    full = measured_profile(weather_site="greensboro", start="07-03", days=history_days + 3,
                            t_step_min=10, n_buildings=100).profile
    hist, run = _split(full, history_days * 144)
    same = bool(np.allclose(run.pv_kw, demo.profile.pv_kw, atol=1e-9)
                and np.allclose(run.temp_outdoor_c, demo.profile.temp_outdoor_c, atol=1e-9))
    out = [Scenario("paper_case", demo.fleet, hist, run, demo.epsilon, demo.sensitivity_kw,
                    "Dong et al.: 100 buildings, 10-min steps, Greensboro TMY3 July 10-12 with "
                    f"measured SERF PV; run steps identical to the demo's: {same}")]
    g = measured_profile(weather_site="golden", start="08-03", days=history_days + 2,
                         t_step_min=15, n_buildings=30).profile
    hist, run = _split(g, history_days * 96)
    out.append(Scenario("golden_15min_august", generate_fleet(30, seed=30), hist, run, 0.1,
                        3.0, "NREL SERF Golden CO, measured PV with its own PSM3 weather, "
                        "15-min steps, August 10-11, 30 buildings"))
    s = measured_profile(weather_site="greensboro", start="08-30", days=history_days + 3,
                         t_step_min=30, n_buildings=40).profile
    hist, run = _split(s, history_days * 48)
    out.append(Scenario("greensboro_30min_september", generate_fleet(40, seed=40), hist, run,
                        0.1, 3.0, "Greensboro TMY3 weather with measured SERF PV, 30-min "
                        "steps, September 6-8, 40 buildings"))
    # a third scenario, added after the controller's soft band was changed and never used
    # to choose anything: another site, season and step length, PV modelled from the same
    # TMY's measured irradiance (so PV and weather share one sky)
    m = measured_profile(weather_site="miami", pv_source="pvlib_model", start="04-13",
                         days=history_days + 3, t_step_min=60, n_buildings=50).profile
    hist, run = _split(m, history_days * 24)
    out.append(Scenario("miami_60min_april", generate_fleet(50, seed=50), hist, run, 0.1, 3.0,
                        "Miami TMY2 weather with PVWatts PV from its own irradiance, 60-min "
                        "steps, April 20-22, 50 buildings"))
    # a cloudy case with no history, as an uploaded profile runs: clear-sky persistence
    # loses to persistence here; neither the tuning case of 'auto' nor its development set
    # (tests/core/test_forecast_selection.py) includes these days
    c = measured_profile(weather_site="golden", start="08-27", days=3, t_step_min=15,
                         n_buildings=30).profile
    out.append(Scenario("golden_15min_cloudy_no_history", generate_fleet(30, seed=31), None, c,
                        0.1, 3.0, "NREL SERF Golden CO, measured PV with its own PSM3 "
                        "weather, 15-min steps, cloudy August 27-29, no history, 30 buildings"))
    return out


SCENARIOS = ("paper_case", "golden_15min_august", "greensboro_30min_september",
             "miami_60min_april", "golden_15min_cloudy_no_history")


def _one(sc: Scenario, controller: str, forecast: str, noise: np.ndarray) -> dict[str, Any]:
    run = sc.run
    spec = ControlSpec(controller=controller, forecast=forecast)
    parts = [run] if sc.history is None else [sc.history, run]
    actual = [np.concatenate([getattr(p, c) for p in parts])
              for c in ("pv_kw", "temp_outdoor_c", "ghi_w_m2")]
    f = build_forecaster(forecast, actual_pv_kw=actual[0], actual_temp_outdoor_c=actual[1],
                         actual_ghi_w_m2=actual[2], horizon_steps=spec.horizon_steps)
    t0 = time.perf_counter()
    r = simulate_closed_loop(sc.fleet, run, run.pv_kw - noise, spec.build(), forecaster=f,
                             noise_kw=noise, history=sc.history)
    wall = time.perf_counter() - t0
    m = run_metrics(sc.fleet, run, r)
    bdays = sc.fleet.size * run.steps * run.t_step_h / 24.0
    lead = forecast_error_by_lead(r.forecasts.pv_kw, run.pv_kw, r.forecasts.persistence_pv_kw,
                                  float(run.pv_kw.max()))
    extra: dict[str, Any] = {}
    if forecast == "auto":
        selection: Any = r.forecasts.settings["selection"]
        extra["auto_share_of_steps"] = selection["pv_kw"]["share_of_steps"]
    return {
        "controller": controller, "forecast": forecast, "wall_s": wall,
        "rmse_all_kw": m.rmse_all_kw, "rmse_inside_envelope_kw": m.rmse_inside_envelope_kw,
        "fraction_inside_envelope": m.fraction_inside_envelope,
        "control_caused_violation_degh_per_building_day": m.control_caused_violation_degh / bdays,
        "forecast_caused_violation_degh_per_building_day":
            m.forecast_caused_violation_degh / bdays,
        "robust_margin_max_c": float(r.forecasts.margin_c.max(initial=0.0)),
        "skill_by_lead": [e["skill"] for e in lead],
        "mae_kw_by_lead": [e["mae_kw"] for e in lead],
        "nmae_by_lead": [e["nmae"] for e in lead],
        **extra,
    }


_SETUP = (
    "import json, sys, time\n"
    "import numpy as np\n"
    "from dpflex.core.closed_loop import simulate_closed_loop\n"
    "from dpflex.core.controllers import ControlSpec\n"
    "from dpflex.core.privacy import PrivacySpec, release_reference_kw\n"
)
_TIMED = (
    "e = r.fleet_power_kw - r.reference_kw\n"
    "print(json.dumps({'wall_s': time.perf_counter() - t, 'cpu_s': time.process_time() - c, "
    "'rmse_all_kw': float(np.sqrt(np.mean(e**2)))}))\n"
)
#: The paper case's MIQP closed loop as main before the forecasts ran it (no forecaster
#: argument: the controller saw the actual future).
_BASELINE = _SETUP + (
    "from dpflex.scenarios.demo import demo_scenario\n"
    "d = demo_scenario()\n"
    f"ref = release_reference_kw(PrivacySpec(epsilon=0.1, sensitivity_kw=3.0, seed={NOISE_SEED}), "
    "d.profile.pv_kw).reference_kw\n"
    "t, c = time.perf_counter(), time.process_time()\n"
    "r = simulate_closed_loop(d.fleet, d.profile, ref, ControlSpec().build())\n"
) + _TIMED
#: The same call with this code and the oracle: the same decisions, so only overhead differs.
_PERFECT_DEMO = _SETUP + (
    "from dpflex.core.forecast import PerfectForecaster\n"
    "from dpflex.scenarios.demo import demo_scenario\n"
    "d = demo_scenario()\n"
    f"ref = release_reference_kw(PrivacySpec(epsilon=0.1, sensitivity_kw=3.0, seed={NOISE_SEED}), "
    "d.profile.pv_kw).reference_kw\n"
    "f = PerfectForecaster(d.profile.pv_kw, d.profile.temp_outdoor_c, d.profile.ghi_w_m2)\n"
    "t, c = time.perf_counter(), time.process_time()\n"
    "r = simulate_closed_loop(d.fleet, d.profile, ref, ControlSpec(forecast='perfect').build(), "
    "forecaster=f)\n"
) + _TIMED
#: This code with the product's default forecaster and the bench's week of history.
_DEFAULT = _SETUP + (
    "from bench.forecast_bench import NOISE_SEED, scenarios\n"
    "from dpflex.core.forecast import build_forecaster\n"
    "sc = scenarios()[0]\n"
    "ref = release_reference_kw(PrivacySpec(epsilon=0.1, sensitivity_kw=3.0, seed=NOISE_SEED), "
    "sc.run.pv_kw).reference_kw\n"
    "spec = ControlSpec()\n"
    "act = [np.concatenate([getattr(sc.history, k), getattr(sc.run, k)]) "
    "for k in ('pv_kw', 'temp_outdoor_c', 'ghi_w_m2')]\n"
    "f = build_forecaster(spec.forecast, actual_pv_kw=act[0], actual_temp_outdoor_c=act[1], "
    "actual_ghi_w_m2=act[2], horizon_steps=spec.horizon_steps)\n"
    "t, c = time.perf_counter(), time.process_time()\n"
    "r = simulate_closed_loop(sc.fleet, sc.run, ref, spec.build(), forecaster=f, "
    "noise_kw=sc.run.pv_kw - ref, history=sc.history)\n"
) + _TIMED


def side_by_side_timing(src: str, log: Any, rounds: int = 3) -> dict[str, Any]:
    """The paper case's MIQP closed loop with the code in ``src`` (main before the
    forecasts) and with this code (the oracle on the same call, and the default
    forecaster), one subprocess per run, the three interleaved in ``rounds`` rounds so a
    changing load meets them alike; wall and CPU time of the loop alone, medians."""
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    kinds = {"baseline": (_BASELINE, src), "perfect": (_PERFECT_DEMO, here),
             "default": (_DEFAULT, here)}
    runs: dict[str, list[dict[str, Any]]] = {k: [] for k in kinds}
    for i in range(rounds):
        for kind, (code, root) in kinds.items():
            log(f"timing round {i + 1}/{rounds}: {kind} ({root})")
            env = {**os.environ, "PYTHONPATH": os.pathsep.join([os.path.join(root, "backend"),
                                                                root])}
            done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                  text=True, check=True, cwd=root)
            row: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
            row["load_1min"] = os.getloadavg()[0]
            runs[kind].append(row)
    wall = {k: float(np.median([r["wall_s"] for r in v])) for k, v in runs.items()}
    cpu = {k: float(np.median([r["cpu_s"] for r in v])) for k, v in runs.items()}
    return {
        "baseline_source": src, "rounds": rounds,
        **{k: {"median_wall_s": wall[k], "median_cpu_s": cpu[k], "runs": v}
           for k, v in runs.items()},
        "wall_ratio_vs_baseline": {k: wall[k] / wall["baseline"] for k in ("perfect", "default")},
        "cpu_ratio_vs_baseline": {k: cpu[k] / cpu["baseline"] for k in ("perfect", "default")},
    }


def forecast_section(
    log: Any, *, baseline_src: str | None = None, only: tuple[str, ...] = SCENARIOS,
    forecasters: tuple[str, ...] = BENCH_FORECASTERS, timing_rounds: int = 3,
) -> dict[str, Any]:
    """The forecast section on the scenarios named in ``only``, for ``forecasters``; with
    ``baseline_src``, the side-by-side timing of the paper case's closed loop."""
    out: dict[str, Any] = {"noise_seed": NOISE_SEED, "forecasters": list(forecasters),
                           "scenarios": {}}
    for sc in scenarios():
        if sc.name not in only:
            continue
        noise = -release_reference_kw(
            PrivacySpec(epsilon=sc.epsilon, sensitivity_kw=sc.sensitivity_kw, seed=NOISE_SEED),
            np.zeros(sc.run.steps)).reference_kw
        rows = []
        for controller in ("miqp", "greedy"):
            for forecast in forecasters:
                log(f"forecast: {sc.name} {controller} {forecast}")
                rows.append(_one(sc, controller, forecast, np.asarray(noise)))
        out["scenarios"][sc.name] = {"note": sc.note, "buildings": sc.fleet.size,
                                     "steps": sc.run.steps, "t_step_min": sc.run.t_step_min,
                                     "history_steps": 0 if sc.history is None
                                     else sc.history.steps,
                                     "runs": rows, "targets": targets(rows)}
    if baseline_src:
        out["paper_case_timing"] = side_by_side_timing(baseline_src, log, timing_rounds)
    return out


def targets(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The issue's targets for the best realistic forecaster (lowest MIQP RMSE)."""
    miqp = {r["forecast"]: r for r in rows if r["controller"] == "miqp"}
    greedy = {r["forecast"]: r for r in rows if r["controller"] == "greedy"}
    realistic = [f for f in miqp if f != "perfect"]
    if not realistic or "perfect" not in miqp:
        return {}
    best = min(realistic, key=lambda f: miqp[f]["rmse_all_kw"])
    b = miqp[best]
    return {
        "best_realistic": best,
        "rmse_all_vs_perfect": b["rmse_all_kw"] / miqp["perfect"]["rmse_all_kw"],
        "within_10pct_of_perfect": b["rmse_all_kw"] <= 1.1 * miqp["perfect"]["rmse_all_kw"],
        "rmse_all_vs_greedy_same_forecasts": b["rmse_all_kw"] / greedy[best]["rmse_all_kw"],
        "no_worse_than_greedy": b["rmse_all_kw"] <= greedy[best]["rmse_all_kw"],
        "control_caused_violation_degh_per_building_day":
            b["control_caused_violation_degh_per_building_day"],
        "violations_within_0_05": b["control_caused_violation_degh_per_building_day"] <= 0.05,
        "ranking_by_rmse_all": sorted(realistic, key=lambda f: miqp[f]["rmse_all_kw"]),
    }
