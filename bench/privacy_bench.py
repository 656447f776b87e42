"""``dpflex bench`` privacy section: the same guarantee for less noise (docs/privacy.md).

The paper's case (100 buildings, 432 ten-minute steps of measured July data, Delta Q =
3 kW) side by side in one process, every closed loop with the same controller and the
paper's perfect forecasts, and the same standardised noise draws (seeded numpy, research
mode) scaled by each configuration's b, so that only the noise scale differs:

- ``today``: epsilon 0.1 per step (b = 30 kW), with its PLD and basic daily figures;
- at one daily target (epsilon_day, delta) = (5.81, 1e-6):
  ``basic_calibrated`` (b = 144 Delta Q / epsilon_day: basic composition meets it),
  ``pld_calibrated`` (the smallest b whose 24-hour PLD composition meets it) and
  ``pld_public_nights`` (the same over the private steps only, at the PV's location,
  SERF in Golden CO: steps with the sun more than 6 degrees below the horizon released as
  0 without noise).

Reported for each: b, the realised noise std over the private steps, tracking RMSE,
control-caused violations, the PLD and basic daily figures; and the ratio of the basic
to the PLD-calibrated noise std.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from dpflex.core.accounting import StepMechanism, calibrate_daily, guarantee_figures
from dpflex.core.closed_loop import simulate_closed_loop
from dpflex.core.controllers import ControlSpec
from dpflex.core.forecast import PerfectForecaster
from dpflex.core.metrics import run_metrics
from dpflex.core.privacy import PrivacySpec, release_reference_kw
from dpflex.core.public_instants import public_instants, steps_per_day_private
from dpflex.scenarios.demo import demo_scenario
from dpflex.scenarios.measured import SERF_LATITUDE, SERF_LONGITUDE

NOISE_SEED = 20180
TARGET_EPSILON_PER_DAY = 5.81
TARGET_DELTA = 1e-6


def privacy_section(log: Any, *, steps: int | None = None,
                    controller: str = "miqp") -> dict[str, Any]:
    """The privacy section of the benchmark (module docstring)."""
    demo = demo_scenario()
    fleet, profile = demo.fleet, demo.profile
    if steps is not None:
        profile = profile.head(steps)
    sensitivity = demo.sensitivity_kw
    per_day = steps_per_day_private(profile.timestamp, profile.t_step_h)
    location = (SERF_LATITUDE, SERF_LONGITUDE)
    public = public_instants(profile.timestamp, *location, t_step_h=profile.t_step_h)
    per_day_private = steps_per_day_private(profile.timestamp, profile.t_step_h, *location)

    t0 = time.perf_counter()
    pld = calibrate_daily(TARGET_EPSILON_PER_DAY, TARGET_DELTA, sensitivity, per_day)
    pld_public = calibrate_daily(TARGET_EPSILON_PER_DAY, TARGET_DELTA, sensitivity,
                                 per_day_private)
    calibration_s = time.perf_counter() - t0
    configs: dict[str, tuple[float, np.ndarray | None, int]] = {
        "today": (sensitivity / demo.epsilon, None, per_day),
        "basic_calibrated": (per_day * sensitivity / TARGET_EPSILON_PER_DAY, None, per_day),
        "pld_calibrated": (pld.noise_scale_kw, None, per_day),
        "pld_public_nights": (pld_public.noise_scale_kw, public, per_day_private),
    }
    out: dict[str, Any] = {
        "inputs": {"buildings": fleet.size, "steps": profile.steps,
                   "t_step_min": profile.t_step_min, "sensitivity_kw": sensitivity,
                   "today_epsilon_per_step": demo.epsilon,
                   "target": {"epsilon_per_day": TARGET_EPSILON_PER_DAY,
                              "delta": TARGET_DELTA},
                   "controller": controller, "forecast": "perfect (the paper's oracle)",
                   "noise_seed": NOISE_SEED,
                   "location_public_instants": {"latitude": location[0],
                                                "longitude": location[1]},
                   "steps_per_day": per_day, "steps_per_day_private": per_day_private},
        "calibration_wall_s": calibration_s,
    }
    t1 = time.perf_counter()
    out["figures_365d_wall_s"] = None
    for name, (b, mask, counted) in configs.items():
        log(f"privacy: {name} (b = {b:.4g} kW)")
        spec = PrivacySpec(epsilon=sensitivity / b, sensitivity_kw=sensitivity, seed=NOISE_SEED,
                           noise_scale_kw=b)
        release = release_reference_kw(spec, profile.pv_kw, public=mask)
        t_fig = time.perf_counter()
        figures = guarantee_figures(StepMechanism("laplace", b, sensitivity), counted,
                                    TARGET_DELTA)
        if name == "today":
            out["figures_365d_wall_s"] = time.perf_counter() - t_fig
        result = simulate_closed_loop(
            fleet, profile, release.reference_kw, ControlSpec(controller=controller).build(),
            forecaster=PerfectForecaster(profile.pv_kw, profile.temp_outdoor_c,
                                         profile.ghi_w_m2),
            noise_kw=release.noise_kw)
        m = run_metrics(fleet, profile, result)
        private = np.ones(profile.steps, dtype=bool) if mask is None else ~mask
        out[name] = {
            "noise_scale_kw": b,
            "epsilon_per_step": sensitivity / b,
            "noise_std_kw": float(np.std(release.noise_kw[private])),
            "noise_std_nominal_kw": float(np.sqrt(2.0) * b),
            "public_steps": int(0 if mask is None else mask.sum()),
            "rmse_all_kw": m.rmse_all_kw,
            "rmse_inside_envelope_kw": m.rmse_inside_envelope_kw,
            "control_caused_violation_degh": m.control_caused_violation_degh,
            "epsilon_per_24h_pld": figures["per_24h"]["epsilon_pld"],
            "epsilon_per_24h_basic": figures["per_24h"]["epsilon_basic"],
            "epsilon_per_365d_pld": figures["per_365d"]["epsilon_pld"],
            "epsilon_per_365d_basic": figures["per_365d"]["epsilon_basic"],
            "wall_s": result.wall_s,
        }
    out["closed_loops_wall_s"] = time.perf_counter() - t1
    basic, tight, nights = (out[k] for k in ("basic_calibrated", "pld_calibrated",
                                              "pld_public_nights"))
    out["ratios"] = {
        "basic_vs_pld_noise_std": basic["noise_std_nominal_kw"] / tight["noise_std_nominal_kw"],
        "basic_vs_pld_public_noise_std": basic["noise_std_nominal_kw"]
        / nights["noise_std_nominal_kw"],
        "pld_vs_basic_rmse_all": tight["rmse_all_kw"] / basic["rmse_all_kw"],
        "pld_public_vs_basic_rmse_all": nights["rmse_all_kw"] / basic["rmse_all_kw"],
    }
    return out


__all__ = ["privacy_section"]
