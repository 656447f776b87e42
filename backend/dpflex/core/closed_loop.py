"""Receding-horizon closed loop over a whole profile, with the information discipline of
docs/forecasts.md.

At the start of step k the controller is given only: the measured indoor temperatures at
t_k, the profile's actuals of the steps before k (and of the history before the run), the
forecasts its forecaster issues from them, and the noise draws (data-independent, drawn up
front). It plans on the forecast reference pv_forecast - noise and on the forecast weather;
the plant then evolves with the actual weather, and tracking is judged against the actual
reference pv_kw - noise_kw. The ``perfect`` forecaster (the paper's oracle) hands the
controller the actual future instead.

Robust comfort: with forecast weather the temperature at the end of the applied step is
uncertain by (1 - a_j)(ΔT_out + R_j A_j ΔGHI / 1000) per building. The band the controller
plans with is tightened, per building, by the largest such lead-0 error seen over the
last ``margin_window_steps`` steps (known only after each step ends), capped at a quarter of
the band's width; the plant's band is unchanged.

Each step is one :class:`dpflex.core.live.stepper.LoopStepper` step (decide from the past,
the plant with the actual weather, observe), the step a live session takes
(docs/live.md, Live stepper).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime

import numpy as np
import numpy.typing as npt

from .compressor import CompressorLimits, SpellState
from .control import Controller, StepStats
from .errors import InvalidParameterError, RunCancelledError
from .fleet import Fleet
from .forecast.base import Forecaster, PastData, StepCalendar
from .live.stepper import LoopStepper
from .profile import Profile

FloatArray = npt.NDArray[np.float64]

ProgressCallback = Callable[[int, int], None]
CancelCheck = Callable[[], bool]


@dataclass(frozen=True)
class StepRecord:
    """What one finished step did, for watching a run as it runs.

    Attributes
    ----------
    step : index k of the step (0-based)
    reference_kw : the reference the fleet tracked at step k [kW]
    fleet_power_kw : Σ_j P_j u_j held during step k [kW]
    pv_kw : PV at step k [kW]
    """

    step: int
    reference_kw: float
    fleet_power_kw: float
    pv_kw: float


StepObserver = Callable[[StepRecord], None]


@dataclass(frozen=True, eq=False)
class ForecastRecord:
    """What the controller was told at every step (the content of forecasts.csv).

    Attributes
    ----------
    forecaster : its name; settings : its manifest description
    pv_kw, temp_outdoor_c, ghi_w_m2 : (K, H) forecast issued at t_k for step k + h
        (nan where k + h is past the run's end)
    persistence_pv_kw : (K,) last measured PV before step k (nan if none), the baseline
        of the skill score
    margin_c : (K, N) band tightening used at step k [°C]
    temp_predicted_c : (K, N) temperature the controller expected at the end of step k
        under the decision it applied [°C]
    """

    forecaster: str
    oracle: bool
    settings: dict[str, object]
    pv_kw: FloatArray
    temp_outdoor_c: FloatArray
    ghi_w_m2: FloatArray
    persistence_pv_kw: FloatArray
    margin_c: FloatArray
    temp_predicted_c: FloatArray

    @property
    def horizon_steps(self) -> int:
        return int(self.pv_kw.shape[1])


@dataclass(frozen=True, eq=False)
class ClosedLoopResult:
    """What a closed-loop run did, step by step.

    Attributes
    ----------
    hvac_on : (K, N) decision held during each step [0/1]
    temp_indoor_c : (K + 1, N) indoor temperature at the start of each step, and after the
        last [°C]
    reference_kw : (K,) the actual reference pv_kw - noise_kw tracking is judged on [kW]
    fleet_power_kw : (K,) Σ_j P_j u_j [kW]
    envelope_min_kw, envelope_max_kw : (K,) flexibility envelope from the actual weather [kW]
    step_stats : one StepStats per step
    wall_s : wall time of the whole loop [s]
    forecasts : what the controller was told
    hvac_locked : (K, N) 1 where compressor protection held the unit in its state at step k
    limits : the minimum on/off times the run kept (None: none)
    initial_spell : the state and spell every unit carried into the run
    """

    hvac_on: npt.NDArray[np.int8]
    temp_indoor_c: FloatArray
    reference_kw: FloatArray
    fleet_power_kw: FloatArray
    envelope_min_kw: FloatArray
    envelope_max_kw: FloatArray
    step_stats: tuple[StepStats, ...]
    wall_s: float
    controller: str
    horizon_steps: int
    forecasts: ForecastRecord
    hvac_locked: npt.NDArray[np.int8] | None = None
    limits: CompressorLimits | None = None
    initial_spell: SpellState | None = None

    @property
    def tracking_error_kw(self) -> FloatArray:
        """fleet_power_kw - reference_kw [kW]."""
        return self.fleet_power_kw - self.reference_kw

    @property
    def steps(self) -> int:
        return int(self.hvac_on.shape[0])


def _history_arrays(
    history: Profile | None,
) -> tuple[FloatArray, FloatArray, FloatArray, tuple[datetime, ...]]:
    if history is None:
        empty = np.zeros(0)
        return empty, empty, empty, ()
    return history.pv_kw, history.temp_outdoor_c, history.ghi_w_m2, history.timestamp


def simulate_closed_loop(  # noqa: C901, PLR0913  the closed loop (docs/model.md) in one place: its inputs, optional observers and per-step order are read top to bottom
    fleet: Fleet,
    profile: Profile,
    reference_kw: npt.ArrayLike,
    controller: Controller,
    *,
    forecaster: Forecaster,
    noise_kw: npt.ArrayLike | None = None,
    history: Profile | None = None,
    robust_margin: bool = True,
    margin_window_steps: int | None = None,
    progress: ProgressCallback | None = None,
    should_cancel: CancelCheck | None = None,
    on_step: StepObserver | None = None,
    compressor: CompressorLimits | None = None,
) -> ClosedLoopResult:
    """Run ``controller`` over every step of ``profile``; apply only each first decision.

    Parameters
    ----------
    reference_kw : (K,) actual reference pv_kw - noise_kw, judged on [kW]
    forecaster : what the controller knows of the future (docs/forecasts.md)
    noise_kw : (K,) the noise draws, known up front; default pv_kw - reference_kw
    history : measured steps before the run (same step length), known to the forecaster
    robust_margin : tighten the planning band by the learned lead-0 error (see module)
    margin_window_steps : how far back the margin looks [steps]; default one day
    progress : ``progress(step, steps)`` after each step
    should_cancel : checked before each step, and handed to the controller, which checks
        it inside the step; True ends the loop with RunCancelledError
    on_step : ``on_step(record)`` after each step, before ``progress``
    compressor : minimum on/off times (hard limits); None: the fleet's own, with 0 where
        it gives none. The spell each unit is in starts from the fleet's
        ``hvac_on_initial`` / ``spell_initial_minutes`` and is advanced by each applied
        decision; the controller sees it at the start of every step (the past only).
    """
    ref = np.asarray(reference_kw, dtype=np.float64)
    n_steps = profile.steps
    if ref.shape != (n_steps,):
        raise InvalidParameterError("reference_kw", f"needs {n_steps} values, got {ref.shape}")
    if not np.all(np.isfinite(ref)):
        raise InvalidParameterError("reference_kw", "must be finite")
    noise = profile.pv_kw - ref if noise_kw is None else np.asarray(noise_kw, dtype=np.float64)
    if noise.shape != (n_steps,):
        raise InvalidParameterError("noise_kw", f"needs {n_steps} values, got {noise.shape}")
    if history is not None and abs(history.t_step_h - profile.t_step_h) > 1e-9:
        raise InvalidParameterError("history", "must have the profile's step length")
    t0 = time.perf_counter()
    h_pv, h_temp, h_ghi, h_stamps = _history_arrays(history)
    n_hist = h_pv.shape[0]
    all_pv = np.concatenate([h_pv, profile.pv_kw])
    all_temp = np.concatenate([h_temp, profile.temp_outdoor_c])
    all_ghi = np.concatenate([h_ghi, profile.ghi_w_m2])
    limits = compressor if compressor is not None else CompressorLimits.resolve(fleet)
    stepper = LoopStepper(
        fleet, profile.t_step_h, controller, forecaster,
        StepCalendar.of(h_stamps + profile.timestamp, profile.t_step_h, n_hist),
        compressor=limits, robust_margin=robust_margin, margin_window_steps=margin_window_steps,
        noise_kw=noise, oracle_reference_kw=ref,
    )
    model = stepper.model
    drive = model.drive_c(profile.temp_outdoor_c, profile.ghi_w_m2)
    horizon = stepper.horizon_steps
    temps = np.empty((n_steps + 1, fleet.size))
    temps[0] = fleet.temp_initial_c
    hvac_on = np.zeros((n_steps, fleet.size), dtype=np.int8)
    env_min = np.zeros(n_steps)
    env_max = np.zeros(n_steps)
    fc_pv = np.full((n_steps, horizon), np.nan)
    fc_temp = np.full((n_steps, horizon), np.nan)
    fc_ghi = np.full((n_steps, horizon), np.nan)
    persist = np.full(n_steps, np.nan)
    margins = np.zeros((n_steps, fleet.size))
    predicted = np.empty((n_steps, fleet.size))
    stats: list[StepStats] = []
    power = fleet.hvac_power_kw
    locked = np.zeros((n_steps, fleet.size), dtype=np.int8)
    for k in range(n_steps):
        if should_cancel is not None and should_cancel():
            raise RunCancelledError(f"cancelled before step {k} of {n_steps}")
        g = n_hist + k  # global index of step k
        past = PastData(all_pv[:g].copy(), all_temp[:g].copy(), all_ghi[:g].copy(),
                        float(np.mean(temps[k])))
        if g > 0:
            persist[k] = all_pv[g - 1]
        env_min[k], env_max[k] = stepper.envelope_kw(temps[k], drive[k])
        # decide (the past only), then the plant with the actual weather, then observe
        outcome = stepper.decide(k, temps[k], past, should_stop=should_cancel)
        lead = outcome.forecast.pv_kw.shape[0]
        fc_pv[k, :lead] = outcome.forecast.pv_kw
        fc_temp[k, :lead] = outcome.forecast.temp_outdoor_c
        fc_ghi[k, :lead] = outcome.forecast.ghi_w_m2
        margins[k] = outcome.margin_c
        hvac_on[k] = outcome.hvac_on
        stats.append(outcome.stats)
        locked[k] = outcome.locked
        predicted[k] = outcome.temp_predicted_c
        temps[k + 1] = model.step_c(temps[k], hvac_on[k], drive[k])
        stepper.observe(k, hvac_on[k], float(profile.temp_outdoor_c[k]),
                        float(profile.ghi_w_m2[k]))
        if on_step is not None:
            on_step(StepRecord(k, float(ref[k]), float(power @ hvac_on[k]),
                               float(profile.pv_kw[k])))
        if progress is not None:
            progress(k + 1, n_steps)
    record = ForecastRecord(
        forecaster=forecaster.name, oracle=forecaster.oracle, settings=forecaster.describe(),
        pv_kw=fc_pv, temp_outdoor_c=fc_temp, ghi_w_m2=fc_ghi, persistence_pv_kw=persist,
        margin_c=margins, temp_predicted_c=predicted,
    )
    return ClosedLoopResult(
        hvac_on=hvac_on,
        temp_indoor_c=temps,
        reference_kw=ref,
        fleet_power_kw=hvac_on @ power,
        envelope_min_kw=env_min,
        envelope_max_kw=env_max,
        step_stats=tuple(stats),
        wall_s=time.perf_counter() - t0,
        controller=controller.name,
        horizon_steps=controller.horizon_steps,
        forecasts=record,
        hvac_locked=locked,
        limits=limits,
        initial_spell=stepper.initial_spell,
    )
