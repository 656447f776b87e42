"""Run metrics (docs/metrics.md): tracking, comfort, switching, energy, solver."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt

from .closed_loop import ClosedLoopResult
from .compressor import spell_summary
from .envelope import one_step_violation_c
from .fleet import Fleet
from .profile import Profile
from .thermal import DiscreteThermalModel

FloatArray = npt.NDArray[np.float64]


def _rmse(x: FloatArray) -> float:
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def _pct(x: FloatArray, q: float) -> float:
    x = x[np.isfinite(x)]
    return float(np.percentile(x, q)) if x.size else float("nan")


@dataclass(frozen=True)
class RunMetrics:
    """Summary of a closed-loop run. Units are in the names.

    Comfort violations are degree-hours outside the band at the end of each step, split by
    cause: ``above_band_after_off_degh`` (the unit was OFF: caused by control),
    ``above_band_after_on_degh`` (ON and still too hot: capacity shortfall),
    ``below_band_after_on_degh`` (ON pushed it below: caused by control) and
    ``below_band_drift_off_degh`` (OFF and drifting below: free-floating, not control).
    ``control_caused_violation_degh`` is exactly the sum of its two causes,
    ``above_band_after_off_degh + below_band_after_on_degh``, and also exactly
    ``avoidable_violation_degh + control_caused_not_avoidable_degh +
    lock_caused_violation_degh``: the part at steps where the other choice would have kept
    the unit inside its band (what control could have prevented at that step), the part
    where both choices left the band (set up by earlier decisions), and the part at steps
    where compressor protection held the unit in its state (a unit locked OFF while too
    hot: the minimum on/off times are hard, comfort soft; 0 without minimums).
    ``above_band_after_on_degh`` and ``below_band_drift_off_degh``
    are not caused by control and not in the total.
    ``forecast_caused_violation_degh`` is the part of the control-caused violation the
    controller did not expect: at each step, how much further outside the band the unit
    ended than the temperature it predicted with the forecast weather (0 with ``perfect``).
    Compressor protection (:mod:`.compressor`): ``starts_per_unit_per_day_*`` count OFF→ON
    switches inside the run; ``spell_*_minutes`` are over complete spells only (the first
    spell of each unit, begun before the run, and the last, cut by its end, are left out;
    nan: none); ``spells_shorter_than_minimum`` counts complete spells shorter than their
    unit's minimum (0 for every controller: the limits are hard);
    ``steps_locked_unit_share`` is the share of (step, unit) pairs held by a lock;
    ``min_on_minutes_max``, ``min_off_minutes_max`` and ``buildings_with_minimums`` say
    which limits the run kept.
    ``steps_easy`` counts the MIQP steps decided by the certified edge plan
    (:mod:`.easy_step`); ``steps_deadline_previous_plan`` and ``steps_deadline_greedy``
    the steps a deadline's fallback decided (:mod:`.deadline`; 0 without a deadline).
    The noise the grid sees, pv - fleet power, differs from the sampled noise by minus the
    tracking error, so its rms difference is ``rmse_all_kw``.
    """

    steps: int
    t_step_h: float
    rmse_all_kw: float
    rmse_inside_envelope_kw: float
    steps_inside_envelope: int
    fraction_inside_envelope: float
    mean_abs_error_kw: float
    max_abs_error_kw: float
    infeasible_demand_kwh: float
    above_band_degh: float
    above_band_after_off_degh: float
    above_band_after_on_degh: float
    below_band_after_on_degh: float
    below_band_drift_off_degh: float
    control_caused_violation_degh: float
    avoidable_violation_degh: float
    forecast_caused_violation_degh: float
    control_caused_not_avoidable_degh: float
    switches_total: int
    switches_per_unit_mean: float
    switches_per_unit_max: int
    switches_per_unit_per_day_mean: float
    lock_caused_violation_degh: float
    starts_per_unit_per_day_mean: float
    starts_per_unit_per_day_max: float
    spell_shortest_on_minutes: float
    spell_longest_on_minutes: float
    spell_shortest_off_minutes: float
    spell_longest_off_minutes: float
    spells_shorter_than_minimum: int
    steps_locked_unit_share: float
    min_on_minutes_max: float
    min_off_minutes_max: float
    buildings_with_minimums: int
    energy_kwh: float
    pv_energy_kwh: float
    pv_absorbed_kwh: float
    pv_absorbed_fraction: float
    solve_time_median_s: float
    solve_time_p95_s: float
    solve_time_max_s: float
    solve_time_total_s: float
    gap_median: float
    gap_p95: float
    gap_max: float
    gap_abs_median: float
    gap_abs_p95: float
    steps_optimal: int
    steps_time_limit: int
    steps_work_limit: int
    steps_heuristic: int
    steps_scip_ran: int
    steps_scip_improved: int
    steps_scip_certified: int
    steps_easy: int
    steps_deadline_previous_plan: int
    steps_deadline_greedy: int
    wall_s: float

    def as_dict(self) -> dict[str, float | int | None]:
        out: dict[str, float | int | None] = {}
        for k, v in asdict(self).items():
            out[k] = None if isinstance(v, float) and not np.isfinite(v) else v
        return out


def run_metrics(fleet: Fleet, profile: Profile, result: ClosedLoopResult) -> RunMetrics:
    """Compute :class:`RunMetrics` of ``result``, a run of ``fleet`` on ``profile``."""
    pv = profile.pv_kw
    t_step_h = profile.t_step_h
    model = DiscreteThermalModel.for_fleet(fleet, t_step_h)
    drive = model.drive_c(profile.temp_outdoor_c, profile.ghi_w_m2)
    err = result.tracking_error_kw
    ref = result.reference_kw
    inside = (ref >= result.envelope_min_kw) & (ref <= result.envelope_max_kw)
    outside_kw = np.maximum(result.envelope_min_kw - ref, 0) + np.maximum(
        ref - result.envelope_max_kw, 0
    )
    temps_end = result.temp_indoor_c[1:]
    on = result.hvac_on > 0
    above = np.maximum(temps_end - fleet.temp_max_c, 0.0)
    below = np.maximum(fleet.temp_min_c - temps_end, 0.0)
    viol_off, viol_on = one_step_violation_c(model, result.temp_indoor_c[:-1], drive)
    # violation caused by the decision held: too hot while OFF, too cold while ON
    caused = np.where(on, below, above)
    other_keeps_inside = np.where(on, viol_off, viol_on) == 0
    hot_off_degh = float(above[~on].sum() * t_step_h)
    cold_on_degh = float(below[on].sum() * t_step_h)
    caused_degh = hot_off_degh + cold_on_degh
    locked = (np.zeros(on.shape, dtype=bool) if result.hvac_locked is None
              else result.hvac_locked > 0)
    avoidable_degh = float(caused[other_keeps_inside & ~locked].sum() * t_step_h)
    not_avoidable_degh = float(caused[~other_keeps_inside & ~locked].sum() * t_step_h)
    lock_degh = float(caused[locked].sum() * t_step_h)
    lim = result.limits
    spells = spell_summary(result.hvac_on, t_step_h, lim)
    pred = result.forecasts.temp_predicted_c
    pred_above = np.maximum(pred - fleet.temp_max_c, 0.0)
    pred_below = np.maximum(fleet.temp_min_c - pred, 0.0)
    surprise = np.where(on, np.maximum(below - pred_below, 0.0),
                        np.maximum(above - pred_above, 0.0))
    switches = np.abs(np.diff(result.hvac_on.astype(np.int16), axis=0)).sum(axis=0)
    days = result.steps * t_step_h / 24.0
    energy_kwh = float(result.fleet_power_kw.sum() * t_step_h)
    pv_energy_kwh = float(pv.sum() * t_step_h)
    absorbed_kwh = float(np.minimum(result.fleet_power_kw, pv).sum() * t_step_h)
    st = result.step_stats
    wall = np.array([s.wall_s for s in st])
    gaps = np.array([s.gap for s in st])
    gaps_abs = np.array([max(s.objective - s.best_bound, 0.0) for s in st])
    scip = {key: sum(bool(s.extra.get(key, 0.0)) for s in st)
            for key in ("scip_ran", "scip_improved", "scip_certified")}
    statuses = [str(s.status) for s in st]
    return RunMetrics(
        steps=result.steps,
        t_step_h=t_step_h,
        rmse_all_kw=_rmse(err),
        rmse_inside_envelope_kw=_rmse(err[inside]),
        steps_inside_envelope=int(inside.sum()),
        fraction_inside_envelope=float(inside.mean()),
        mean_abs_error_kw=float(np.mean(np.abs(err))),
        max_abs_error_kw=float(np.max(np.abs(err))),
        infeasible_demand_kwh=float(outside_kw.sum() * t_step_h),
        above_band_degh=float(above.sum() * t_step_h),
        above_band_after_off_degh=hot_off_degh,
        above_band_after_on_degh=float(above[on].sum() * t_step_h),
        below_band_after_on_degh=cold_on_degh,
        below_band_drift_off_degh=float(below[~on].sum() * t_step_h),
        control_caused_violation_degh=caused_degh,
        avoidable_violation_degh=avoidable_degh,
        control_caused_not_avoidable_degh=not_avoidable_degh,
        forecast_caused_violation_degh=float(surprise.sum() * t_step_h),
        switches_total=int(switches.sum()),
        switches_per_unit_mean=float(switches.mean()),
        switches_per_unit_max=int(switches.max()),
        switches_per_unit_per_day_mean=float(switches.mean() / days) if days > 0 else 0.0,
        lock_caused_violation_degh=lock_degh,
        starts_per_unit_per_day_mean=spells.starts_per_unit_per_day_mean,
        starts_per_unit_per_day_max=spells.starts_per_unit_per_day_max,
        spell_shortest_on_minutes=spells.spell_shortest_on_minutes,
        spell_longest_on_minutes=spells.spell_longest_on_minutes,
        spell_shortest_off_minutes=spells.spell_shortest_off_minutes,
        spell_longest_off_minutes=spells.spell_longest_off_minutes,
        spells_shorter_than_minimum=spells.spells_shorter_than_minimum,
        steps_locked_unit_share=float(locked.mean()) if locked.size else 0.0,
        min_on_minutes_max=0.0 if lim is None else float(lim.min_on_minutes.max(initial=0.0)),
        min_off_minutes_max=0.0 if lim is None else float(lim.min_off_minutes.max(initial=0.0)),
        buildings_with_minimums=0 if lim is None else int(
            ((lim.min_on_minutes > 0) | (lim.min_off_minutes > 0)).sum()),
        energy_kwh=energy_kwh,
        pv_energy_kwh=pv_energy_kwh,
        pv_absorbed_kwh=absorbed_kwh,
        pv_absorbed_fraction=absorbed_kwh / pv_energy_kwh if pv_energy_kwh > 0 else float("nan"),
        solve_time_median_s=_pct(wall, 50),
        solve_time_p95_s=_pct(wall, 95),
        solve_time_max_s=float(wall.max()),
        solve_time_total_s=float(wall.sum()),
        gap_median=_pct(gaps, 50),
        gap_p95=_pct(gaps, 95),
        gap_max=_pct(gaps, 100),
        gap_abs_median=_pct(gaps_abs, 50),
        gap_abs_p95=_pct(gaps_abs, 95),
        steps_optimal=statuses.count("optimal"),
        steps_time_limit=statuses.count("time_limit"),
        steps_work_limit=statuses.count("work_limit"),
        steps_heuristic=statuses.count("heuristic"),
        steps_scip_ran=scip["scip_ran"],
        steps_scip_improved=scip["scip_improved"],
        steps_scip_certified=scip["scip_certified"],
        steps_easy=sum(bool(s.extra.get("easy_step", 0.0)) for s in st),
        steps_deadline_previous_plan=sum(
            s.deadline is not None and s.deadline.decided_by == "previous_plan" for s in st),
        steps_deadline_greedy=sum(
            s.deadline is not None and s.deadline.decided_by == "greedy" for s in st),
        wall_s=result.wall_s,
    )
