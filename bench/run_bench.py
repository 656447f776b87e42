"""``dpflex bench``: the controllers side by side on the same inputs, in one process.

(a) the naive cvxpy -> SCIP formulation for a few steps at a fixed per-step limit,
(b) the greedy priority stack, (c) the MIQP controller with the product's defaults, over
the paper's case (100 buildings, 432 ten-minute steps of measured July data), the
perfect-foresight physical limit, the first-step-weight trade-off, longer horizons, and
the MIQP / decomposition path at 100, 1,000 and 10,000 buildings (these sections plan on
the paper's perfect forecasts), then the forecast section (:mod:`bench.forecast_bench`):
every forecaster on the paper's case and two unseen scenarios, and the compressor section
(:mod:`bench.compressor_bench`): minimum on/off times of 0-30 min on the paper's case,
and the easy-step section (:mod:`bench.easy_bench`): references beyond the fleet's range
at 1,000 and 10,000 buildings, the edge path off and on.
Prints one JSON document and keeps it in bench/results/latest.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from dpflex.core.closed_loop import ClosedLoopResult, simulate_closed_loop
from dpflex.core.control import StepContext
from dpflex.core.controllers import ControlSpec
from dpflex.core.envelope import unit_freedom
from dpflex.core.fleet import Fleet
from dpflex.core.fleet_gen import generate_fleet
from dpflex.core.forecast import PerfectForecaster
from dpflex.core.metrics import run_metrics
from dpflex.core.mpc import MiqpController, MiqpSettings
from dpflex.core.privacy import PrivacySpec, release_reference_kw
from dpflex.core.profile import Profile
from dpflex.core.thermal import DiscreteThermalModel
from dpflex.scenarios.demo import demo_scenario
from dpflex.scenarios.measured import measured_profile
from dpflex.services.run_execution import software_versions

from .bound import perfect_foresight_rmse_kw
from .naive import NaiveCvxpyController

RESULTS = Path(__file__).parent / "results" / "latest.json"
NOISE_SEED = 20180  # seeded so every controller sees the same reference (research mode)


def _pct(values: list[float], q: float) -> float | None:
    arr = np.array([v for v in values if np.isfinite(v)])
    return float(np.percentile(arr, q)) if arr.size else None


def oracle(profile: Profile) -> PerfectForecaster:
    """The paper's perfect-forecast assumption, under which the controller sections of this
    benchmark compare controllers (the forecast section measures realistic forecasters)."""
    return PerfectForecaster(profile.pv_kw, profile.temp_outdoor_c, profile.ghi_w_m2)


def summarise(fleet: Fleet, profile: Profile, result: ClosedLoopResult) -> dict[str, Any]:
    m = run_metrics(fleet, profile, result)
    times = [s.wall_s for s in result.step_stats]
    gaps = [s.gap for s in result.step_stats]
    return {
        "steps": result.steps,
        "wall_s": result.wall_s,
        "solve_time_s": {"median": _pct(times, 50), "p95": _pct(times, 95),
                         "max": max(times)},
        "gap": {"median": _pct(gaps, 50), "p95": _pct(gaps, 95)},
        "rmse_all_kw": m.rmse_all_kw,
        "rmse_inside_envelope_kw": m.rmse_inside_envelope_kw,
        "fraction_inside_envelope": m.fraction_inside_envelope,
        "control_caused_violation_degh": m.control_caused_violation_degh,
        "avoidable_violation_degh": m.avoidable_violation_degh,
        "drift_below_band_off_degh": m.below_band_drift_off_degh,
        "above_band_after_on_degh": m.above_band_after_on_degh,
        "steps_optimal": m.steps_optimal,
        "steps_time_limit": m.steps_time_limit,
        "switches_per_unit_per_day_mean": m.switches_per_unit_per_day_mean,
    }


def _window(profile: Profile, start: int, steps: int) -> Profile:
    sl = slice(start, start + steps)
    return Profile(profile.timestamp[sl], profile.pv_kw[sl], profile.temp_outdoor_c[sl],
                   profile.ghi_w_m2[sl], profile.t_step_h)


def naive_vs_miqp(
    fleet: Fleet, profile: Profile, ref: np.ndarray, miqp: ClosedLoopResult,
    args: argparse.Namespace,
) -> dict[str, Any]:
    """Both formulations decide the same steps from the same states (the MIQP run's
    trajectory around noon of the first day, when PV and heat make every unit matter)."""
    model = DiscreteThermalModel.for_fleet(fleet, profile.t_step_h)
    drive = model.drive_c(profile.temp_outdoor_c, profile.ghi_w_m2)
    horizon = ControlSpec().horizon_steps
    steps = [72 + 4 * i for i in range(args.naive_steps)]
    naive = NaiveCvxpyController(MiqpSettings(), time_limit_s=args.naive_time_limit_s)
    naive.reset(model)
    rows: dict[str, list[float]] = {"naive_solve_time_s": [], "naive_objective": [],
                                    "miqp_solve_time_s": [], "miqp_objective": [],
                                    "miqp_bound": []}
    for k in steps:
        temps = miqp.temp_indoor_c[k]
        ctx = StepContext(k, temps, drive[k:k + horizon], ref[k:k + horizon],
                          unit_freedom(model, temps, drive[k]))
        a = naive.decide(ctx)
        ctrl = MiqpController()
        ctrl.reset(model)
        b = ctrl.decide(ctx)
        rows["naive_solve_time_s"].append(a.stats.wall_s)
        rows["naive_objective"].append(a.stats.objective)
        rows["miqp_solve_time_s"].append(b.stats.wall_s)
        rows["miqp_objective"].append(b.stats.objective)
        rows["miqp_bound"].append(b.stats.best_bound)
    return {
        "steps": steps, "time_limit_s": args.naive_time_limit_s, **rows,
        "naive_estimated_full_run_h": float(np.mean(rows["naive_solve_time_s"]))
        * profile.steps / 3600,
        "note": "the naive model has no first-step band rule, so its optimum can only be "
        "lower or equal; a higher objective is its incumbent at the time limit",
    }


def paper_case(args: argparse.Namespace, log: Any) -> dict[str, Any]:
    demo = demo_scenario()
    fleet, profile = demo.fleet, demo.profile
    privacy = PrivacySpec(epsilon=demo.epsilon, sensitivity_kw=demo.sensitivity_kw,
                          seed=NOISE_SEED)
    ref = release_reference_kw(privacy, profile.pv_kw).reference_kw
    defaults = ControlSpec()
    out: dict[str, Any] = {
        "inputs": {"buildings": fleet.size, "steps": profile.steps,
                   "t_step_min": profile.t_step_min, "epsilon": demo.epsilon,
                   "sensitivity_kw": demo.sensitivity_kw, "noise_seed": NOISE_SEED,
                   "data": "demo_scenario(): Greensboro TMY3 July 10-12 + measured SERF PV"},
        "defaults": defaults.as_dict(),
    }

    log("greedy")
    greedy = simulate_closed_loop(fleet, profile, ref, ControlSpec(controller="greedy").build(),
                                  forecaster=oracle(profile))
    out["greedy"] = summarise(fleet, profile, greedy)
    log("miqp (defaults)")
    miqp = simulate_closed_loop(fleet, profile, ref, defaults.build(), forecaster=oracle(profile))
    out["miqp"] = summarise(fleet, profile, miqp)

    log("naive cvxpy -> SCIP")
    out["naive"] = naive_vs_miqp(fleet, profile, ref, miqp, args)

    log("perfect-foresight bound")
    bound = perfect_foresight_rmse_kw(fleet, profile, ref)
    g_all, m_all = out["greedy"]["rmse_all_kw"], out["miqp"]["rmse_all_kw"]
    out["physical_limit"] = {
        "rmse_all_kw": bound,
        "greedy_above_limit": g_all / bound - 1,
        "capture_of_headroom": (g_all - m_all) / (g_all - bound) if g_all > bound else None,
    }

    log("first-step weight 4")
    fsw = simulate_closed_loop(fleet, profile, ref,
                               replace(defaults, first_step_weight=4.0).build(),
                               forecaster=oracle(profile))
    out["first_step_weight_4"] = summarise(fleet, profile, fsw)

    log("horizons")
    day = profile.head(args.horizon_steps_window)
    horizons = {}
    for h in (6, 12, 24):
        r = simulate_closed_loop(fleet, day, ref[: day.steps],
                                 replace(defaults, horizon_steps=h).build(),
                                 forecaster=oracle(day))
        horizons[str(h)] = summarise(fleet, day, r)
    out["horizons_first_day"] = horizons

    naive_t = float(np.median(out["naive"]["naive_solve_time_s"]))
    out["ratios"] = {
        "miqp_rmse_all_vs_greedy": m_all / g_all,
        "miqp_rmse_inside_vs_greedy": out["miqp"]["rmse_inside_envelope_kw"]
        / out["greedy"]["rmse_inside_envelope_kw"],
        "naive_step_time_vs_miqp": naive_t / out["miqp"]["solve_time_s"]["median"],
        "naive_objective_vs_miqp_median": float(np.median(
            np.array(out["naive"]["naive_objective"]) / np.array(out["naive"]["miqp_objective"]))),
        "miqp_wall_vs_greedy_wall": miqp.wall_s / max(greedy.wall_s, 1e-9),
    }
    return out


def scale(args: argparse.Namespace, log: Any) -> dict[str, Any]:
    out = {}
    for n in args.sizes:
        log(f"scale {n}")
        mp = measured_profile(n_buildings=n, start="07-10", days=1)
        window = _window(mp.profile, 66, args.scale_steps)  # 11:00 onwards: PV and heat
        fleet = generate_fleet(n, seed=n)
        ref = release_reference_kw(PrivacySpec(epsilon=0.1, sensitivity_kw=3.0,
                                               seed=NOISE_SEED), window.pv_kw).reference_kw
        ctrl = MiqpController()
        t0 = time.perf_counter()
        r = simulate_closed_loop(fleet, window, ref, ctrl, forecaster=oracle(window))
        s = summarise(fleet, window, r)
        s["scip_used"] = n <= ctrl.settings.scip_max_buildings
        s["wall_s"] = time.perf_counter() - t0
        if n > ctrl.settings.scip_max_buildings:
            # the same run with the per-building subproblems in a 2-process pool
            with ProcessPoolExecutor(max_workers=2) as pool:
                t0 = time.perf_counter()
                rp = simulate_closed_loop(fleet, window, ref, MiqpController(executor=pool),
                                          forecaster=oracle(window))
            times = [st.wall_s for st in rp.step_stats]
            s["process_pool_2"] = {"wall_s": time.perf_counter() - t0,
                                   "solve_time_s": {"median": _pct(times, 50),
                                                    "max": max(times)},
                                   "same_decisions": bool(np.array_equal(rp.hvac_on, r.hvac_on))}
        out[str(n)] = s
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="dpflex bench", description=__doc__)
    p.add_argument("--naive-steps", type=int, default=3)
    p.add_argument("--naive-time-limit-s", type=float, default=10.0)
    p.add_argument("--horizon-steps-window", type=int, default=144,
                   help="steps of the paper case on which horizons 6, 12, 24 are compared")
    p.add_argument("--sizes", type=int, nargs="+", default=[100, 1000, 10000])
    p.add_argument("--scale-steps", type=int, default=6)
    p.add_argument("--out", type=Path, default=RESULTS)
    p.add_argument("--no-forecast", action="store_true",
                   help="skip the forecast section (realistic forecasters against perfect)")
    p.add_argument("--no-compressor", action="store_true",
                   help="skip the compressor section (minimum on/off times 0-30 min)")
    p.add_argument("--no-easy", action="store_true",
                   help="skip the easy-step section (references beyond the fleet's range)")
    p.add_argument("--easy-steps", type=int, default=6,
                   help="steps the easy-step section times per run")
    p.add_argument("--compressor-steps", type=int, default=144,
                   help="steps of the paper case the compressor section runs")
    p.add_argument("--baseline-src",
                   help="forecast section: also time an older checkout's closed loop")
    args = p.parse_args(argv)
    t0 = time.perf_counter()

    def log(what: str) -> None:
        print(f"[{time.perf_counter() - t0:7.1f} s] {what}", flush=True, file=sys.stderr)

    doc = {
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
        "versions": software_versions(),
        "miqp_settings": asdict(MiqpSettings()),
        "paper_case": paper_case(args, log),
        "scale": scale(args, log),
    }
    if not args.no_easy:
        from .easy_bench import easy_section

        doc["easy_steps"] = easy_section(log, (1000, 10000), args.easy_steps)
    if not args.no_compressor:
        from .compressor_bench import compressor_section

        doc["compressor"] = compressor_section(log, args.compressor_steps)
    if not args.no_forecast:
        from .forecast_bench import forecast_section

        doc["forecast"] = forecast_section(log, baseline_src=args.baseline_src)
    doc["total_wall_s"] = time.perf_counter() - t0
    text = json.dumps(doc, indent=2, default=float)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")
    print(text)
    return 0
