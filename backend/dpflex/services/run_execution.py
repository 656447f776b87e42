"""Run execution, the use case of one run end to end: release the reference, close the
loop, measure, describe (a :class:`~dpflex.core.run_output.RunOutput`).

The CLI, the worker and the tests all call :func:`execute_run`. No HTTP, no SQL.
"""

from __future__ import annotations

import platform
import time
from datetime import UTC, datetime
from importlib import metadata
from typing import Any

import numpy as np

from dpflex import __version__
from dpflex.core.closed_loop import (
    CancelCheck,
    ClosedLoopResult,
    ProgressCallback,
    StepObserver,
    simulate_closed_loop,
)
from dpflex.core.compressor import (
    CompressorDefaults,
    CompressorLimits,
    SpellState,
    minimum_steps,
    resolve_default,
    start_summary,
)
from dpflex.core.controllers import ControlSpec
from dpflex.core.fleet import Fleet
from dpflex.core.forecast import (
    SiteLocation,
    UploadedForecast,
    build_forecaster,
    forecast_error_by_lead,
)
from dpflex.core.metrics import RunMetrics, run_metrics
from dpflex.core.privacy import (
    NoiseRelease,
    PrivacyAccounting,
    PrivacySpec,
    privacy_accounting,
    release_reference_kw,
)
from dpflex.core.profile import Profile
from dpflex.core.public_instants import (
    DEFAULT_SUN_BELOW_DEG,
    public_instants,
    steps_per_day_private,
)
from dpflex.core.run_output import RunOutput

PRIVACY_SCOPE = (
    "The guarantee covers the released reference (reference_kw) and whatever is computed "
    "from it alone, per step as stated; windows compose as listed. The fleet's tracking "
    "error makes the noise the grid sees (pv_kw - fleet_power_kw) differ from the sampled "
    "noise by -tracking_error_kw; the schedules, temperatures and pv_kw in the exports are "
    "not private. A seeded run is reproducible and therefore NOT private."
)

FORMULATION = (
    "Per step (docs/model.md, Control problem): min sum_t w_t Q (sum_j P_j u_j(t) - r(t))^2 "
    "+ sum_j [R_w sum_t (T_j(t) - setpoint_j)^2 + soft-band penalty], u binary; solved exactly "
    "as a choice of one on/off sequence per building (temperatures eliminated in closed form; "
    "move blocking above 8 free decisions); on the applied step a choice that leaves the "
    "band while the other keeps the unit inside is excluded, and so is any sequence that "
    "ends a spell (the carried-in one included) before the unit's minimum on/off time "
    "(hard limits; a locked unit is exempt from the band rule). Incumbent: local search from "
    "the shifted previous plan, the priority stack and the Lagrangian best response, plus "
    "pair moves; bound: Lagrangian dual (= convex relaxation); SCIP (one model per fleet "
    "and horizon, updated each step) while the gap exceeds mip_gap, up to "
    "solve_time_limit_s. The controller plans on forecasts issued at the start of each step "
    "from the past only (docs/forecasts.md; see forecast), unless forecast is 'perfect' (the "
    "paper's oracle)."
)


def software_versions() -> dict[str, str]:
    """Versions of dpflex and of the libraries that decide its numbers."""
    out = {"dpflex": __version__, "python": platform.python_version()}
    for dist in ("numpy", "scipy", "opendp", "pyscipopt", "cvxpy", "pandas", "pvlib",
                 "pvanalytics"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    from pyscipopt import Model

    out["scip"] = str(Model().version())
    return out


def _forecaster(control: ControlSpec, profile: Profile, history: Profile | None,
                uploaded: UploadedForecast | None, uploaded_source: dict[str, Any] | None,
                location: SiteLocation | None, name: str | None = None) -> Any:
    parts = [profile] if history is None else [history, profile]
    return build_forecaster(
        name or control.forecast,
        actual_pv_kw=np.concatenate([p.pv_kw for p in parts]),
        actual_temp_outdoor_c=np.concatenate([p.temp_outdoor_c for p in parts]),
        actual_ghi_w_m2=np.concatenate([p.ghi_w_m2 for p in parts]),
        horizon_steps=control.horizon_steps, uploaded=uploaded,
        uploaded_source=uploaded_source, location=location,
    )


def execute_run(  # noqa: PLR0913  the run's specs, its data sources and the worker's hooks (progress, cancel, observer), all but the specs optional
    fleet: Fleet,
    profile: Profile,
    privacy: PrivacySpec,
    control: ControlSpec,
    *,
    data: dict[str, Any] | None = None,
    history: Profile | None = None,
    uploaded: UploadedForecast | None = None,
    uploaded_source: dict[str, Any] | None = None,
    location: SiteLocation | None = None,
    public_location: tuple[float, float] | None = None,
    progress: ProgressCallback | None = None,
    should_cancel: CancelCheck | None = None,
    on_step: StepObserver | None = None,
    organisation_compressor: CompressorDefaults | None = None,
) -> RunOutput:
    """Release the reference for ``profile`` under ``privacy``, run the closed loop with
    ``control``, and describe the run in a manifest (``data`` describes the inputs).

    ``organisation_compressor``: the organisation's compressor defaults, applied to the
    units whose fleet row gives none where the run's control says none (the manifest's
    ``compressor.defaults`` says which applied).

    ``history`` (measured steps before the run), ``uploaded`` (the operator's forecasts)
    and ``location`` (of the PV, for pvlib's clear sky and ``auto``'s night rule) inform
    the forecaster only; without ``location`` the forecaster is told ``public_location``
    (the PV source's site: a run and a live session at one site forecast alike).

    ``public_location`` (latitude, longitude) [deg] of the PV source makes the steps with
    the sun more than 6 degrees below the horizon public (``docs/privacy.md``): released
    as 0 without noise, nothing spent; the private steps per day of the accounting are
    then counted at that location.
    """
    started = datetime.now(UTC)
    t0 = time.perf_counter()
    public = None
    per_day_private = None
    if public_location is not None:
        lat, lon = public_location
        public = public_instants(profile.timestamp, lat, lon, t_step_h=profile.t_step_h)
        per_day_private = steps_per_day_private(profile.timestamp, profile.t_step_h, lat, lon)
    accounting = privacy_accounting(privacy, profile.steps, profile.t_step_h, public=public,
                                    steps_per_day_private=per_day_private)
    release = release_reference_kw(privacy, profile.pv_kw, public=public)
    if location is None and public_location is not None:
        location = SiteLocation(*public_location)
    forecaster = _forecaster(control, profile, history, uploaded, uploaded_source, location)
    org = organisation_compressor or CompressorDefaults()
    default_on = resolve_default(control.min_on_minutes_default, org.min_on_minutes)
    default_off = resolve_default(control.min_off_minutes_default, org.min_off_minutes)
    default_starts = resolve_default(None, org.max_starts_per_hour, float("inf"))
    limits = CompressorLimits.resolve(fleet, default_on.value, default_off.value,
                                      default_starts.value)
    result = simulate_closed_loop(
        fleet, profile, release.reference_kw, control.build(), forecaster=forecaster,
        noise_kw=release.noise_kw, history=history, robust_margin=control.robust_margin,
        progress=progress, should_cancel=should_cancel, on_step=on_step, compressor=limits,
    )
    metrics = run_metrics(fleet, profile, result)
    perfect: RunMetrics | None = None
    if control.value_of_information and control.forecast != "perfect":
        oracle = simulate_closed_loop(
            fleet, profile, release.reference_kw, control.build(),
            forecaster=_forecaster(control, profile, history, None, None, None, "perfect"),
            noise_kw=release.noise_kw, history=history, robust_margin=control.robust_margin,
            should_cancel=should_cancel, compressor=limits,
        )
        perfect = run_metrics(fleet, profile, oracle)
    manifest = build_manifest(
        fleet, profile, privacy, control, release, accounting, metrics,
        data=data or {}, started=started, wall_s=time.perf_counter() - t0,
    )
    manifest["privacy"]["public_steps"] = public_steps_record(public, public_location)
    manifest["forecast"] = json_safe(forecast_summary(profile, result, metrics, perfect, history))
    manifest["compressor"] = json_safe(compressor_summary(fleet, limits, profile.t_step_h))
    manifest["compressor"]["defaults"] = json_safe({  # no maximum of starts: null
        "min_on_minutes": default_on.record(), "min_off_minutes": default_off.record(),
        "max_starts_per_hour": default_starts.record()})
    manifest["compressor"] |= json_safe(start_summary(result.hvac_on, limits,
                                                      profile.t_step_h,
                                                      SpellState.initial(fleet).hvac_on))
    return RunOutput(fleet, profile, privacy, control, release, accounting, result, metrics,
                     manifest, public)


def public_steps_record(public: np.ndarray | None,
                        location: tuple[float, float] | None) -> dict[str, Any]:
    """The manifest's ``privacy.public_steps``: which steps were released as 0 without
    noise (their ``noise_kw`` is ``pv_kw``, so ``reference_kw = pv_kw - noise_kw``)."""
    if public is None or location is None:
        return {"count": 0, "steps": [], "location": None,
                "rule": "no location: every step is private (noised)"}
    return {
        "count": int(np.count_nonzero(public)),
        "steps": [int(i) for i in np.flatnonzero(public)],
        "location": {"latitude": float(location[0]), "longitude": float(location[1])},
        "sun_below_deg": DEFAULT_SUN_BELOW_DEG,
        "rule": "a step is public when the sun (pvlib solar position, apparent elevation) "
        f"stays more than {DEFAULT_SUN_BELOW_DEG:g} degrees below the horizon for the whole "
        "step: released as reference_kw = 0 without noise, nothing spent; noise_kw = pv_kw "
        "there so that reference_kw = pv_kw - noise_kw holds",
    }


def compressor_summary(fleet: Fleet, limits: CompressorLimits, t_step_h: float
                       ) -> dict[str, Any]:
    """The manifest's compressor section: the minimum on/off times the run kept."""
    steps_on = minimum_steps(limits.min_on_minutes, t_step_h)
    steps_off = minimum_steps(limits.min_off_minutes, t_step_h)
    return {
        "min_on_minutes_max": float(limits.min_on_minutes.max(initial=0.0)),
        "min_off_minutes_max": float(limits.min_off_minutes.max(initial=0.0)),
        "min_on_steps_max": int(steps_on.max(initial=0)),
        "min_off_steps_max": int(steps_off.max(initial=0)),
        "buildings_with_limits": int(((limits.min_on_minutes > 0)
                                      | (limits.min_off_minutes > 0)).sum()),
        "buildings_from_fleet": int((~np.isnan(fleet.min_on_minutes)
                                     | ~np.isnan(fleet.min_off_minutes)).sum()),
        "max_starts_per_hour_min": float(limits.max_starts_per_hour.min(initial=np.inf)),
        "buildings_with_start_limit": int(np.isfinite(limits.max_starts_per_hour).sum()),
        "rule": "hard limits: a unit whose spell is shorter than its minimum keeps its state, "
        "and an OFF unit whose starts of the last 60 minutes reach its maximum stays OFF "
        "(comfort stays soft; a violation while locked is lock_caused_violation_degh); a "
        "minimum that is not a multiple of the step rounds up to ceil(minimum / step) steps",
    }


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (JSON has no nan)."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, float | np.floating):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def forecast_summary(
    profile: Profile, result: ClosedLoopResult, metrics: RunMetrics,
    perfect: RunMetrics | None, history: Profile | None,
) -> dict[str, Any]:
    """The manifest's forecast section: forecaster, settings, error by lead, value of
    information."""
    rec = result.forecasts
    peak = float(np.max(profile.pv_kw, initial=0.0))
    out: dict[str, Any] = {
        "forecaster": rec.forecaster,
        "oracle": rec.oracle,
        "label": "perfect: the paper's oracle assumption (the actual future), not achievable"
        if rec.oracle else f"{rec.forecaster}: realistic, from the past only",
        "settings": rec.settings,
        "information": "at the start of step k the controller knows the indoor temperatures "
        "at t_k, the actuals of steps < k (and of the history), the forecasts issued at or "
        "before t_k and the noise draws; the plant evolves with the actuals; tracking is "
        "judged against the actual reference pv_kw - noise_kw",
        "history_steps": 0 if history is None else history.steps,
        "robust_margin_max_c": float(rec.margin_c.max(initial=0.0)),
        "robust_margin_mean_c": float(rec.margin_c.mean()) if rec.margin_c.size else 0.0,
        "pv_peak_kw": peak,
        "error_by_lead": forecast_error_by_lead(rec.pv_kw, profile.pv_kw,
                                                rec.persistence_pv_kw, peak),
        "tracking_rmse_all_kw": metrics.rmse_all_kw,
        "tracking_rmse_inside_envelope_kw": metrics.rmse_inside_envelope_kw,
        "value_of_information": None,
    }
    if perfect is not None:
        out["value_of_information"] = {
            "perfect_rmse_all_kw": perfect.rmse_all_kw,
            "perfect_rmse_inside_envelope_kw": perfect.rmse_inside_envelope_kw,
            "perfect_control_caused_violation_degh": perfect.control_caused_violation_degh,
            "rmse_all_increase_kw": metrics.rmse_all_kw - perfect.rmse_all_kw,
            "rmse_all_ratio": metrics.rmse_all_kw / perfect.rmse_all_kw
            if perfect.rmse_all_kw > 0 else None,
            "meaning": "the same noise and controller with the paper's oracle forecasts",
        }
    return out


def build_manifest(  # noqa: PLR0913  one argument per section of the manifest
    fleet: Fleet,
    profile: Profile,
    privacy: PrivacySpec,
    control: ControlSpec,
    release: NoiseRelease,
    accounting: PrivacyAccounting,
    metrics: RunMetrics,
    *,
    data: dict[str, Any],
    started: datetime,
    wall_s: float,
) -> dict[str, Any]:
    """The run's manifest.json content (docs/formats.md, manifest.json)."""
    noise = np.asarray(release.noise_kw)
    return {
        "format": "dpflex-run/1",
        "created_utc": started.isoformat(),
        "wall_s": wall_s,
        "privacy": {
            "mechanism": privacy.mechanism,
            "epsilon": privacy.epsilon,
            "delta": privacy.delta,
            "sensitivity_kw": privacy.sensitivity_kw,
            "scale_kw": privacy.scale_kw,
            "seeded": release.seeded,
            "seed": privacy.seed,
            "library": release.library,
            "daily_target": None if privacy.daily_target is None
            else privacy.daily_target.as_dict(),
            "accounting": accounting.as_dict(),
            "scope": PRIVACY_SCOPE,
            "noise_sample_mean_kw": float(noise.mean()),
            "noise_sample_std_kw": float(noise.std()),
        },
        "control": {
            **control.as_dict(),
            "formulation": FORMULATION if control.controller == "miqp" else
            "greedy priority stack: must-ON units, then free units hottest first while "
            "each brings the aggregate closer to the reference (no look-ahead)",
            "solver": "SCIP via PySCIPOpt" if control.controller == "miqp" else None,
        },
        "data": {
            **data,
            "fleet": {**dict(data.get("fleet", {})), "buildings": fleet.size,
                      "hvac_power_total_kw": float(fleet.hvac_power_kw.sum())},
            "profile": {
                **dict(data.get("profile", {})),
                "steps": profile.steps,
                "t_step_min": profile.t_step_min,
                "start": profile.timestamp[0].isoformat(),
                "end": profile.timestamp[-1].isoformat(),
                "negative_pv_clipped": profile.negative_pv_clipped,
            },
        },
        "metrics": metrics.as_dict(),
        "versions": software_versions(),
    }
