"""Controller settings as the user gives them, and the controller they build."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from .budget import MAX_STEP_WORK_LIMIT
from .compressor import MAX_MIN_SPELL_MINUTES
from .control import Controller
from .deadline import DeadlineController
from .errors import InvalidParameterError
from .forecast import DEFAULT_FORECAST, check_forecast_name
from .greedy import GreedyController
from .mpc import MiqpController, MiqpSettings
from .sequences import ComfortWeights

CONTROLLERS = ("miqp", "greedy")
MAX_HORIZON_STEPS = 48
MAX_SOLVE_TIME_LIMIT_S = 600.0
"""Longest SCIP time limit a run may ask for per step [s] (no step runs unbounded)."""
MIN_STEP_WORK_LIMIT = 1_000_000
_MIQP = MiqpSettings()  # the product's defaults live in MiqpSettings and ComfortWeights


def _check_minimum_minutes(name: str, value: object) -> None:
    """None (not given) or a number of minutes in [0, MAX_MIN_SPELL_MINUTES]."""
    if value is None:
        return
    if not (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value) and 0 <= value <= MAX_MIN_SPELL_MINUTES):
        raise InvalidParameterError(
            name, f"must be a number of minutes in [0, {MAX_MIN_SPELL_MINUTES:g}], "
            f"got {value!r}")


def _check_deadline_s(deadline: object) -> None:
    """``deadline_s``: None, or seconds in [0, MAX_SOLVE_TIME_LIMIT_S]."""
    if deadline is not None and not (
            isinstance(deadline, int | float) and not isinstance(deadline, bool)
            and math.isfinite(deadline) and 0 <= deadline <= MAX_SOLVE_TIME_LIMIT_S):
        raise InvalidParameterError(
            "deadline_s", f"must be a number of seconds in [0, {MAX_SOLVE_TIME_LIMIT_S:g}] "
            f"or null (no deadline), got {deadline!r}")


@dataclass(frozen=True)
class ControlSpec:
    """What the operator chooses (docs/model.md, Control problem); defaults are the product's.

    Attributes
    ----------
    controller : "miqp" (default) or "greedy"
    horizon_steps : N_p [steps]
    tracking_weight_per_kw2 : Q [1/kW²]
    comfort_weight_per_c2 : R_w [1/°C²]
    first_step_weight : multiplier of Q on the applied step [-]
    comfort_penalty_per_c : soft-band penalty per °C outside the band per step
    comfort_penalty_per_c2 : soft-band penalty per °C² outside the band per step
    solve_time_limit_s : SCIP wall-clock safety cap per step [s], at most
        MAX_SOLVE_TIME_LIMIT_S (work limits end a solve first; see MiqpSettings)
    mip_gap : relative gap at which SCIP stops [-]
    step_work_limit : work budget of the heuristics per step [sequence evaluations, see
        :mod:`dpflex.core.budget`], in [MIN_STEP_WORK_LIMIT, MAX_STEP_WORK_LIMIT]
    scip_work_limit : SCIP's work per step [nodes x candidate sequences] (MiqpSettings)
    forecast : what the controller knows of the future (docs/forecasts.md): one of
        dpflex.core.forecast.FORECASTERS; ``perfect`` is the paper's oracle assumption
    robust_margin : tighten the planning band by the learned forecast error
    value_of_information : also run the same noise with ``perfect`` (one more closed loop)
    min_on_minutes_default, min_off_minutes_default : the run's minimum on and off time
        [min] in [0, MAX_MIN_SPELL_MINUTES], for buildings whose fleet row gives none (0:
        no limit); None (default): the organisation's default, else no limit
        (:func:`.compressor.resolve_defaults`); hard limits every controller keeps
    deadline_s : time the MIQP may take per step [s] in [0, MAX_SOLVE_TIME_LIMIT_S]; a
        step that misses it is decided by the previous plan shifted one step, else the
        greedy stack (:mod:`.deadline`). None (default): no deadline, the MIQP decides
        every step. Ignored by the greedy controller.
    """

    controller: str = "miqp"
    horizon_steps: int = _MIQP.horizon_steps
    tracking_weight_per_kw2: float = _MIQP.tracking_weight_per_kw2
    comfort_weight_per_c2: float = _MIQP.comfort.comfort_weight_per_c2
    first_step_weight: float = _MIQP.first_step_weight
    comfort_penalty_per_c: float = _MIQP.comfort.penalty_per_c
    comfort_penalty_per_c2: float = _MIQP.comfort.penalty_per_c2
    solve_time_limit_s: float = _MIQP.solve_time_limit_s
    mip_gap: float = _MIQP.mip_gap
    step_work_limit: int = _MIQP.step_work_limit
    scip_work_limit: int = _MIQP.scip_work_limit
    forecast: str = DEFAULT_FORECAST
    robust_margin: bool = True
    value_of_information: bool = False
    min_on_minutes_default: float | None = None
    min_off_minutes_default: float | None = None
    deadline_s: float | None = None

    def __post_init__(self) -> None:
        check_forecast_name(self.forecast)
        for flag in ("robust_margin", "value_of_information"):
            if not isinstance(getattr(self, flag), bool):
                raise InvalidParameterError(flag, f"must be true or false, got "
                                                  f"{getattr(self, flag)!r}")
        if self.controller not in CONTROLLERS:
            raise InvalidParameterError(
                "controller", f"must be one of {', '.join(CONTROLLERS)}, got {self.controller!r}"
            )
        if not (isinstance(self.horizon_steps, int) and 1 <= self.horizon_steps
                <= MAX_HORIZON_STEPS):
            raise InvalidParameterError(
                "horizon_steps", f"must be an integer in [1, {MAX_HORIZON_STEPS}], "
                f"got {self.horizon_steps!r}"
            )
        positive = ("tracking_weight_per_kw2", "first_step_weight", "solve_time_limit_s")
        non_negative = ("comfort_weight_per_c2", "comfort_penalty_per_c",
                        "comfort_penalty_per_c2", "mip_gap")
        for name in positive + non_negative:
            value = getattr(self, name)
            ok = isinstance(value, int | float) and math.isfinite(value)
            ok = ok and (value > 0 if name in positive else value >= 0)
            if not ok:
                sign = "> 0" if name in positive else ">= 0"
                raise InvalidParameterError(name, f"must be a finite number {sign}, got {value!r}")
        if self.solve_time_limit_s > MAX_SOLVE_TIME_LIMIT_S:
            raise InvalidParameterError(
                "solve_time_limit_s", f"must be at most {MAX_SOLVE_TIME_LIMIT_S:g} s, "
                f"got {self.solve_time_limit_s!r}"
            )
        for name in ("min_on_minutes_default", "min_off_minutes_default"):
            _check_minimum_minutes(name, getattr(self, name))
        _check_deadline_s(self.deadline_s)
        work = self.step_work_limit
        if not (isinstance(work, int) and not isinstance(work, bool)
                and MIN_STEP_WORK_LIMIT <= work <= MAX_STEP_WORK_LIMIT):
            raise InvalidParameterError(
                "step_work_limit", f"must be an integer in [{MIN_STEP_WORK_LIMIT}, "
                f"{MAX_STEP_WORK_LIMIT}] sequence evaluations, got {work!r}"
            )
        scip = self.scip_work_limit
        if not (isinstance(scip, int) and not isinstance(scip, bool)
                and 1 <= scip <= MAX_STEP_WORK_LIMIT):
            raise InvalidParameterError(
                "scip_work_limit", f"must be an integer in [1, {MAX_STEP_WORK_LIMIT}] "
                f"(nodes x candidate sequences), got {scip!r}")

    def as_dict(self) -> dict[str, object]:
        return asdict(self)

    def build(self) -> Controller:
        """The controller these settings describe."""
        if self.controller == "greedy":
            return GreedyController()
        miqp = MiqpController(
            MiqpSettings(
                horizon_steps=self.horizon_steps,
                tracking_weight_per_kw2=self.tracking_weight_per_kw2,
                first_step_weight=self.first_step_weight,
                comfort=ComfortWeights(
                    self.comfort_weight_per_c2, self.comfort_penalty_per_c,
                    self.comfort_penalty_per_c2,
                ),
                solve_time_limit_s=self.solve_time_limit_s,
                mip_gap=self.mip_gap,
                step_work_limit=self.step_work_limit,
                scip_work_limit=self.scip_work_limit,
            )
        )
        if self.deadline_s is None:
            return miqp
        return DeadlineController(miqp, self.deadline_s)
