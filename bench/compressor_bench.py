"""``dpflex bench`` compressor section: what minimum on/off times cost on the paper's case.

The paper's case (100 buildings, 10-minute steps of measured July data, the same seeded
noise as the controller sections, perfect forecasts) with the same minimum on and off
time for every unit, 0, 10, 20 and 30 min, side by side in one process: tracking RMSE,
control-caused comfort violations (and the part held by a lock), starts per unit per
day, spells, closed-loop wall time; for the MIQP controller and the greedy stack.
Run alone with ``python -m bench.compressor_bench [--steps K]``; ``--starts`` measures
instead a maximum of starts per hour (none, 1, 2, 3, 6; no minimum on/off time) into
``results/compressor_starts.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from dpflex.core.closed_loop import simulate_closed_loop
from dpflex.core.compressor import CompressorLimits
from dpflex.core.controllers import ControlSpec
from dpflex.core.forecast import PerfectForecaster
from dpflex.core.metrics import run_metrics
from dpflex.core.privacy import PrivacySpec, release_reference_kw
from dpflex.core.profile import Profile
from dpflex.scenarios.demo import demo_scenario

MINIMUMS_MIN = (0.0, 10.0, 20.0, 30.0)
DEFAULT_STEPS = 144  # the first day of the paper's three (432 steps in all)
NOISE_SEED = 20180  # as bench.run_bench: every controller sees the same reference
RESULTS = Path(__file__).parent / "results" / "compressor.json"
STARTS_PER_HOUR = (None, 1.0, 2.0, 3.0, 6.0)  # None: no limit; at 10-min steps 3 never binds
STARTS_RESULTS = Path(__file__).parent / "results" / "compressor_starts.json"


def _head(profile: Profile, steps: int) -> Profile:
    sl = slice(0, steps)
    return Profile(profile.timestamp[sl], profile.pv_kw[sl], profile.temp_outdoor_c[sl],
                   profile.ghi_w_m2[sl], profile.t_step_h)


def compressor_section(log: Any, steps: int = DEFAULT_STEPS) -> dict[str, Any]:
    """The trade-off table: one closed loop per controller and minimum."""
    demo = demo_scenario()
    fleet = demo.fleet
    profile = _head(demo.profile, min(steps, demo.profile.steps))
    privacy = PrivacySpec(epsilon=demo.epsilon, sensitivity_kw=demo.sensitivity_kw,
                          seed=NOISE_SEED)
    ref = release_reference_kw(privacy, demo.profile.pv_kw).reference_kw[: profile.steps]
    rows: dict[str, dict[str, Any]] = {}
    for controller in ("miqp", "greedy"):
        for minimum in MINIMUMS_MIN:
            log(f"compressor {controller} min on/off {minimum:g} min")
            limits = CompressorLimits(np.full(fleet.size, minimum), np.full(fleet.size, minimum))
            forecaster = PerfectForecaster(profile.pv_kw, profile.temp_outdoor_c,
                                           profile.ghi_w_m2)
            t0 = time.perf_counter()
            r = simulate_closed_loop(fleet, profile, ref,
                                     ControlSpec(controller=controller).build(),
                                     forecaster=forecaster, compressor=limits)
            wall = time.perf_counter() - t0
            m = run_metrics(fleet, profile, r)
            rows[f"{controller}_{minimum:g}min"] = {
                "controller": controller,
                "min_on_off_minutes": minimum,
                "rmse_all_kw": m.rmse_all_kw,
                "rmse_inside_envelope_kw": m.rmse_inside_envelope_kw,
                "fraction_inside_envelope": m.fraction_inside_envelope,
                "control_caused_violation_degh": m.control_caused_violation_degh,
                "lock_caused_violation_degh": m.lock_caused_violation_degh,
                "avoidable_violation_degh": m.avoidable_violation_degh,
                "starts_per_unit_per_day_mean": m.starts_per_unit_per_day_mean,
                "starts_per_unit_per_day_max": m.starts_per_unit_per_day_max,
                "switches_per_unit_per_day_mean": m.switches_per_unit_per_day_mean,
                "spell_shortest_on_minutes": m.spell_shortest_on_minutes,
                "spell_shortest_off_minutes": m.spell_shortest_off_minutes,
                "spells_shorter_than_minimum": m.spells_shorter_than_minimum,
                "steps_locked_unit_share": m.steps_locked_unit_share,
                "closed_loop_wall_s": wall,
                "solve_time_median_s": m.solve_time_median_s,
                "steps_optimal": m.steps_optimal,
            }
    base = {c: rows[f"{c}_0min"]["rmse_all_kw"] for c in ("miqp", "greedy")}
    for row in rows.values():
        row["rmse_all_vs_no_minimum"] = row["rmse_all_kw"] / base[row["controller"]]
    return {
        "inputs": {"buildings": fleet.size, "steps": profile.steps,
                   "t_step_min": profile.t_step_min, "noise_seed": NOISE_SEED,
                   "forecast": "perfect (the paper's oracle)",
                   "data": "demo_scenario(): Greensboro TMY3 July + measured SERF PV, "
                           f"its first {profile.steps} steps"},
        "runs": rows,
    }


def starts_section(log: Any, steps: int = DEFAULT_STEPS) -> dict[str, Any]:
    """The maximum-starts table: one closed loop per controller and maximum."""
    from dpflex.core.compressor import SpellState, start_summary

    demo = demo_scenario()
    fleet = demo.fleet
    profile = _head(demo.profile, min(steps, demo.profile.steps))
    privacy = PrivacySpec(epsilon=demo.epsilon, sensitivity_kw=demo.sensitivity_kw,
                          seed=NOISE_SEED)
    ref = release_reference_kw(privacy, demo.profile.pv_kw).reference_kw[: profile.steps]
    rows: dict[str, dict[str, Any]] = {}
    for controller in ("miqp", "greedy"):
        for starts in STARTS_PER_HOUR:
            label = "none" if starts is None else f"{starts:g}"
            log(f"compressor {controller} max starts per hour {label}")
            zero = np.zeros(fleet.size)
            limits = CompressorLimits(zero, zero, np.full(fleet.size, starts or np.inf))
            forecaster = PerfectForecaster(profile.pv_kw, profile.temp_outdoor_c,
                                           profile.ghi_w_m2)
            t0 = time.perf_counter()
            r = simulate_closed_loop(fleet, profile, ref,
                                     ControlSpec(controller=controller).build(),
                                     forecaster=forecaster, compressor=limits)
            wall = time.perf_counter() - t0
            m = run_metrics(fleet, profile, r)
            hour = start_summary(r.hvac_on, limits, profile.t_step_h,
                                 SpellState.initial(fleet).hvac_on)
            rows[f"{controller}_{label}"] = {
                "controller": controller, "max_starts_per_hour": starts,
                "rmse_all_kw": m.rmse_all_kw,
                "control_caused_violation_degh": m.control_caused_violation_degh,
                "lock_caused_violation_degh": m.lock_caused_violation_degh,
                "starts_per_unit_per_day_mean": m.starts_per_unit_per_day_mean,
                "starts_per_unit_per_day_max": m.starts_per_unit_per_day_max,
                "max_starts_in_any_hour": hour["max_starts_in_any_hour"],
                "starts_over_limit": hour["starts_over_limit"],
                "steps_locked_unit_share": m.steps_locked_unit_share,
                "closed_loop_wall_s": wall,
            }
    base = {c: rows[f"{c}_none"]["rmse_all_kw"] for c in ("miqp", "greedy")}
    for row in rows.values():
        row["rmse_all_vs_no_limit"] = row["rmse_all_kw"] / base[row["controller"]]
    return {
        "inputs": {"buildings": fleet.size, "steps": profile.steps,
                   "t_step_min": profile.t_step_min, "noise_seed": NOISE_SEED,
                   "forecast": "perfect (the paper's oracle)",
                   "data": "demo_scenario(): Greensboro TMY3 July + measured SERF PV, "
                           f"its first {profile.steps} steps"},
        "runs": rows,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.compressor_bench", description=__doc__)
    p.add_argument("--steps", type=int, default=DEFAULT_STEPS)
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--starts", action="store_true",
                   help="the maximum-starts table instead of the minimum on/off one")
    args = p.parse_args(argv)
    if args.out is None:
        args.out = STARTS_RESULTS if args.starts else RESULTS
    t0 = time.perf_counter()

    def log(what: str) -> None:
        print(f"[{time.perf_counter() - t0:7.1f} s] {what}", flush=True, file=sys.stderr)

    doc = (starts_section if args.starts else compressor_section)(log, args.steps)
    doc["total_wall_s"] = time.perf_counter() - t0
    text = json.dumps(doc, indent=2, default=float)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
