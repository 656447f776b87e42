"""One step of the closed loop (docs/model.md, docs/forecasts.md), for a simulated run and
a live session alike (docs/live.md, Live stepper).

:class:`LoopStepper` holds what the loop carries from one step to the next: the
forecaster, the controller (and its plan), the spell every unit is in and the lead-0
weather errors the robust margin learns from. Each step is

1. ``decide(k, temp_c, past)``: the forecaster issues from ``past`` (the actuals of the
   steps before k) only; the controller decides step k on the forecast reference
   pv_forecast - noise and the forecast weather, the planning band tightened by the
   margin; or ``replay(...)`` of a step decided elsewhere (the same state, no solve);
2. the plant (a simulation's model with the actual weather, or the real fleet) holds the
   decision over the step;
3. ``observe(k, hvac_on_applied, temp_outdoor_c, ghi_w_m2)``: the states the units really
   held advance their spells; the step's measured weather teaches the margin (None: the
   meter was silent, the margin learns nothing from the step).

``core.closed_loop.simulate_closed_loop`` is this loop with the profile as plant, so a
session fed the simulation's inputs decides exactly what the simulation decides.

Masks (None or all False: nothing changes): ``held_on`` / ``held_off`` are units taken as
they are (a stale unit at its thermostat's state): in the compressor view each is locked
in that state this step (its spell starts there, at least one step long), so the plan
counts its power as base load and the step sends it no command. ``excluded`` units (offline)
are locked OFF over the whole horizon and planned at their set-point temperature: no
power, no command, and a comfort cost that is a constant (no choice of the plan changes
it); they are returned OFF and flagged.

Robust comfort: the planning band is tightened per building by the largest lead-0 error
(1 - a_j)(ΔT_out + R_j A_j ΔGHI / 1000) seen over the last ``margin_window_steps`` steps,
capped at a quarter of the band's width.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..compressor import CompressorLimits, CompressorState, SpellState, step_minutes
from ..control import Controller, SolveStatus, StepContext, StepStats
from ..envelope import UnitFreedom, unit_freedom
from ..errors import InvalidParameterError
from ..fleet import Fleet
from ..forecast.base import ForecastBlock, Forecaster, PastData, StepCalendar
from ..thermal import DiscreteThermalModel

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
Int8Array = npt.NDArray[np.int8]

#: Largest share of a building's band width the robust margin may take from each side.
MAX_MARGIN_SHARE = 0.25


def tightened_model(model: DiscreteThermalModel, margin_c: FloatArray) -> DiscreteThermalModel:
    """``model`` with its band narrowed by ``margin_c`` (N,) [°C] on each side."""
    f = model.fleet
    tight = dataclasses.replace(f, temp_min_c=f.temp_min_c + margin_c,
                                temp_max_c=f.temp_max_c - margin_c)
    return DiscreteThermalModel(tight, model.t_step_h, model.decay, model.cooling_drop_c)


@dataclass(frozen=True, eq=False)
class StepOutcome:
    """What deciding (or replaying) step k produced.

    Attributes
    ----------
    k : the step
    hvac_on : (N,) decision held during step k [0/1] (excluded units 0, held units their
        held state)
    plan : (N, H) the controller's plan after the step (None: a controller without one)
    stats : the solver's record (a replayed step: a placeholder, status heuristic, nan
        objective, ``extra["replayed"] = 1``)
    forecast : what the forecaster issued at t_k for steps k .. k + H - 1
    margin_c : (N,) band tightening used [°C]
    temp_predicted_c : (N,) temperature the controller expects at the end of step k under
        the decision and the forecast weather [°C]
    reference_seen_kw : (H,) the reference the controller planned on [kW]
    locked : (N,) 1 where compressor protection held the unit in its state (held and
        excluded units not counted)
    envelope_min_kw, envelope_max_kw : the flexibility envelope the controller planned
        with (forecast weather, planning band, every lock) [kW]
    held : (N,) units taken as they are (no command); excluded : (N,) offline units
    """

    k: int
    hvac_on: Int8Array
    plan: FloatArray | None
    stats: StepStats
    forecast: ForecastBlock
    margin_c: FloatArray
    temp_predicted_c: FloatArray
    reference_seen_kw: FloatArray
    locked: Int8Array
    envelope_min_kw: float
    envelope_max_kw: float
    held: BoolArray
    excluded: BoolArray


@dataclass(frozen=True, eq=False)
class _Prepared:
    """A step up to the controller's call."""

    k: int
    block: ForecastBlock
    drive_seen_c: FloatArray
    reference_seen_kw: FloatArray
    margin_c: FloatArray
    context: StepContext
    locked: Int8Array
    held_on: BoolArray
    held_off: BoolArray
    excluded: BoolArray


def _mask(name: str, value: npt.ArrayLike | None, n: int) -> BoolArray:
    if value is None:
        return np.zeros(n, dtype=bool)
    arr = np.asarray(value, dtype=bool)
    if arr.shape != (n,):
        raise InvalidParameterError(name, f"needs {n} values, got {arr.shape}")
    return arr


class LoopStepper:
    """The closed loop one step at a time (see the module).

    Parameters
    ----------
    fleet : the buildings; t_step_h : step length [h]
    controller, forecaster : the policy and what it knows of the future
    calendar : the public time grid (history and run); the run has
        ``calendar.steps - calendar.n_history`` steps K
    compressor : minimum on/off times; None: the fleet's own (0 where it gives none)
    robust_margin, margin_window_steps : the band tightening (module); the window
        defaults to one day
    noise_kw : (K,) the noise draws, known up front [kW]
    oracle_reference_kw : (K,) the actual reference an oracle forecaster (``perfect``)
        plans on; None: its forecast PV less the noise
    """

    def __init__(  # noqa: PLR0913  the loop's inputs, as simulate_closed_loop takes them
        self, fleet: Fleet, t_step_h: float, controller: Controller, forecaster: Forecaster,
        calendar: StepCalendar, *, compressor: CompressorLimits | None = None,
        robust_margin: bool = True, margin_window_steps: int | None = None,
        noise_kw: npt.ArrayLike, oracle_reference_kw: npt.ArrayLike | None = None,
    ) -> None:
        self.steps = calendar.steps - calendar.n_history
        noise = np.asarray(noise_kw, dtype=np.float64)
        if noise.shape != (self.steps,):
            raise InvalidParameterError("noise_kw",
                                        f"needs {self.steps} values, got {noise.shape}")
        self.noise_kw = noise
        self.oracle_reference_kw = (None if oracle_reference_kw is None
                                    else np.asarray(oracle_reference_kw, dtype=np.float64))
        self.fleet = fleet
        self.t_step_h = float(t_step_h)
        self.controller = controller
        self.forecaster = forecaster
        self.calendar = calendar
        forecaster.start(calendar)
        self.model = DiscreteThermalModel.for_fleet(fleet, t_step_h)
        controller.reset(self.model)
        self.horizon_steps = max(controller.horizon_steps, 1)
        self.robust_margin = robust_margin
        self.window_steps = margin_window_steps or max(1, round(24.0 / t_step_h))
        self.max_margin_c = MAX_MARGIN_SHARE * (fleet.temp_max_c - fleet.temp_min_c)
        self.limits = compressor if compressor is not None else CompressorLimits.resolve(fleet)
        self.initial_spell = SpellState.initial(fleet)
        self.spell = self.initial_spell
        self.lead0_error_c = np.zeros((self.steps, fleet.size))  # |actual - forecast| on T
        self.next_step = 0
        self._drive_seen0_c: FloatArray | None = None  # lead-0 drive of the pending step

    # -- the step -------------------------------------------------------------------

    @property
    def compressor_state(self) -> CompressorState:
        """The minimum on/off times and every unit's spell at the start of the next step."""
        return CompressorState(self.limits, self.spell, self.t_step_h)

    def envelope_kw(self, temp_c: npt.ArrayLike, drive_c: npt.ArrayLike) -> tuple[float, float]:
        """The envelope [Σ must-ON P, Σ not must-OFF P] of the next step from ``temp_c``
        under ``drive_c`` (N,) (e.g. the actual weather), the run's band and the
        compressor locks [kW]."""
        state = self.compressor_state
        lock_on, lock_off = ((state.locked_on, state.locked_off) if self.limits.active
                             else (None, None))
        freedom = unit_freedom(self.model, temp_c, drive_c, lock_on, lock_off)
        power = self.fleet.hvac_power_kw
        return float(power[freedom.must_on].sum()), float(power[~freedom.must_off].sum())

    def decide(  # noqa: PLR0913  the step's inputs and its three masks
        self, k: int, temp_c: npt.ArrayLike, past: PastData, *,
        held_on: npt.ArrayLike | None = None, held_off: npt.ArrayLike | None = None,
        excluded: npt.ArrayLike | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> StepOutcome:
        """Decide step ``k`` from the temperatures ``temp_c`` (N,) at t_k [°C] and the
        actuals ``past`` of every step before k; ``should_stop`` is handed to the
        controller (it raises RunCancelledError when it returns True)."""
        prep = self._prepare(k, temp_c, past, held_on, held_off, excluded, should_stop)
        decision = self.controller.decide(prep.context)
        plan = getattr(self.controller, "plan", None)
        return self._outcome(prep, decision.hvac_on, None if plan is None else plan.copy(),
                             decision.stats)

    def replay(  # noqa: PLR0913  decide's inputs, the decision taken and its path
        self, k: int, temp_c: npt.ArrayLike, past: PastData, hvac_on: npt.ArrayLike,
        plan: npt.ArrayLike | None, *, decided_by: str | None = None,
        held_on: npt.ArrayLike | None = None, held_off: npt.ArrayLike | None = None,
        excluded: npt.ArrayLike | None = None,
    ) -> StepOutcome:
        """Stand in for :meth:`decide` of a step decided elsewhere, without solving: the
        forecaster issues as it did, the controller's plan becomes ``plan`` (under a
        deadline ``decided_by`` says which path decided, docs/solver.md; None: the
        MIQP). Call :meth:`observe` after it as after decide."""
        prep = self._prepare(k, temp_c, past, held_on, held_off, excluded, None)
        restored = None if plan is None else np.asarray(plan, dtype=np.float64).copy()
        restore = getattr(self.controller, "restore_plan", None)
        if restore is not None:
            restore(restored, decided_by)
        stats = StepStats(SolveStatus.HEURISTIC, 0.0, float("nan"), extra={"replayed": 1.0})
        return self._outcome(prep, np.asarray(hvac_on), restored, stats)

    def observe(self, k: int, hvac_on_applied: npt.ArrayLike, temp_outdoor_c: float | None,
                ghi_w_m2: float | None) -> None:
        """After step ``k``: the states the units held (N,) and the step's measured mean
        weather [°C], [W/m²] (None: unknown, the margin learns nothing)."""
        if self._drive_seen0_c is None or k != self.next_step:
            raise InvalidParameterError("k", f"step {k} was not decided (next step: "
                                             f"{self.next_step})")
        self.spell = self.spell.advance(hvac_on_applied, self.t_step_h)
        if temp_outdoor_c is not None and ghi_w_m2 is not None:
            actual = self.model.drive_c(temp_outdoor_c, ghi_w_m2)
            self.lead0_error_c[k] = np.abs(actual - self._drive_seen0_c)
        self._drive_seen0_c = None
        self.next_step = k + 1

    # -- pieces ---------------------------------------------------------------------

    def _prepare(  # noqa: PLR0913  decide's inputs
        self, k: int, temp_c: npt.ArrayLike, past: PastData,
        held_on: npt.ArrayLike | None, held_off: npt.ArrayLike | None,
        excluded: npt.ArrayLike | None, should_stop: Callable[[], bool] | None,
    ) -> _Prepared:
        if k != self.next_step or self._drive_seen0_c is not None:
            raise InvalidParameterError("k", f"step {k} is not the next step "
                                             f"({self.next_step}, observed or not)")
        n = self.fleet.size
        on_mask, off_mask = _mask("held_on", held_on, n), _mask("held_off", held_off, n)
        out_mask = _mask("excluded", excluded, n)
        if (on_mask & off_mask).any() or ((on_mask | off_mask) & out_mask).any():
            raise InvalidParameterError("held_on", "a unit is in more than one of held_on, "
                                                   "held_off, excluded")
        temps = np.asarray(temp_c, dtype=np.float64)
        if temps.shape != (n,):
            raise InvalidParameterError("temp_c", f"needs {n} values, got {temps.shape}")
        if not np.all(np.isfinite(temps[~out_mask])):
            raise InvalidParameterError("temp_c", "must be finite for every unit not excluded")
        end = min(k + self.horizon_steps, self.steps)
        block = self.forecaster.forecast(past, end - k)
        drive_seen = self.model.drive_c(block.temp_outdoor_c, block.ghi_w_m2)
        if self.forecaster.oracle and self.oracle_reference_kw is not None:
            ref_seen = self.oracle_reference_kw[k:end]
        else:
            ref_seen = block.pv_kw - self.noise_kw[k:end]
        margin = np.zeros(n)
        plan_model = None
        if self.robust_margin and k > 0:
            w0 = max(0, k - self.window_steps)
            margin = np.minimum(self.lead0_error_c[w0:k].max(axis=0), self.max_margin_c)
            if margin.any():
                plan_model = tightened_model(self.model, margin)
        state = self.compressor_state
        locked = (state.locked.astype(np.int8) if self.limits.active
                  else np.zeros(n, dtype=np.int8))
        masked = bool(on_mask.any() or off_mask.any() or out_mask.any())
        if masked:
            state = self._masked_state(state, on_mask, off_mask, out_mask)
            temps = np.where(out_mask, self.fleet.temp_setpoint_c, temps)
        if state.limits.active:
            lock_on, lock_off = state.locked_on, state.locked_off
        else:
            lock_on, lock_off = None, None
        freedom = unit_freedom(plan_model or self.model, temps, drive_seen[0], lock_on, lock_off)
        ctx = StepContext(k, temps, drive_seen, ref_seen, freedom, should_stop, plan_model,
                          state)
        return _Prepared(k, block, drive_seen, ref_seen, margin, ctx, locked, on_mask,
                         off_mask, out_mask)

    def _masked_state(self, state: CompressorState, held_on: BoolArray, held_off: BoolArray,
                      excluded: BoolArray) -> CompressorState:
        """The compressor view with held units locked in their state this step and
        excluded units locked OFF over the horizon."""
        d = step_minutes(self.t_step_h)
        on = state.spell.hvac_on.copy()
        minutes = state.spell.minutes.copy()
        min_on = self.limits.min_on_minutes.copy()
        min_off = self.limits.min_off_minutes.copy()
        held = held_on | held_off
        on[held_on] = True
        on[held_off | excluded] = False
        minutes[held | excluded] = 0.0
        min_on[held_on] = np.maximum(min_on[held_on], d)
        min_off[held_off] = np.maximum(min_off[held_off], d)
        min_off[excluded] = np.maximum(min_off[excluded], self.horizon_steps * d)
        return CompressorState(CompressorLimits(min_on, min_off), SpellState(on, minutes),
                               self.t_step_h)

    def _outcome(self, prep: _Prepared, hvac_on: npt.ArrayLike, plan: FloatArray | None,
                 stats: StepStats) -> StepOutcome:
        decided = np.asarray(hvac_on).astype(np.int8)
        decided[prep.held_on] = 1
        decided[prep.held_off | prep.excluded] = 0
        ctx = prep.context
        self._drive_seen0_c = prep.drive_seen_c[0]
        predicted = self.model.step_c(ctx.temp_c, decided, prep.drive_seen_c[0])
        predicted = np.where(prep.excluded, np.nan, predicted)
        freedom: UnitFreedom = ctx.freedom
        power = self.fleet.hvac_power_kw
        return StepOutcome(
            k=prep.k, hvac_on=decided, plan=plan, stats=stats, forecast=prep.block,
            margin_c=prep.margin_c, temp_predicted_c=predicted,
            reference_seen_kw=np.asarray(prep.reference_seen_kw, dtype=np.float64),
            locked=prep.locked,
            envelope_min_kw=float(power[freedom.must_on].sum()),
            envelope_max_kw=float(power[~freedom.must_off].sum()),
            held=prep.held_on | prep.held_off, excluded=prep.excluded,
        )
