"""Request and response bodies of live sessions (docs/live.md): ``/api/live`` and the
public live link."""

from __future__ import annotations

from datetime import datetime
from typing import TYPE_CHECKING, Any, Literal, get_type_hints

from pydantic import AwareDatetime, BaseModel, ConfigDict, Field, create_model

from dpflex.services.live_sessions import StepView

from .schemas import MAX_ID, ControlIn

#: Where a live session's public link lives (``/public/live/{token}``).
PUBLIC_LIVE_PATH = "/public/live"

LiveMode = Literal["shadow", "dispatch"]

LIVE_EXAMPLE: dict[str, Any] = {
    "fleet_id": 1, "pv_source_id": 1,
    "privacy": {"epsilon_per_day": 1.0, "delta": 1e-6},
    "control": {"controller": "greedy", "forecast": "persistence"},
    "step_minutes": 10, "start_at": "2024-07-01T12:00:00Z", "steps": 144,
    "clock": {"speed": 60.0}, "mode": "shadow",
}
"""The example body of ``POST /api/live`` (the docs page shows it): the demo's fleet and
PV source (ids 1 after ``POST /api/demo`` on a new database), a day of ten-minute steps
from 2024-07-01 12:00 UTC on a clock running 60 times the wall clock from the instant the
session is made; every OpenAPI example is posted by the tests."""

TELEMETRY_EXAMPLE: dict[str, Any] = {
    "meter": [{"valid_at": "2024-07-01T12:00:00Z", "pv_kw": 812.4, "temp_outdoor_c": 31.2,
               "ghi_w_m2": 880}],
    "buildings": [{"building_id": "b0001", "valid_at": "2024-07-01T12:00:00Z",
                   "temp_indoor_c": 23.1, "hvac_on": 1}],
}
"""docs/live.md, Telemetry in: readings of the example session's t_0 (the demo's first
building)."""


class LivePrivacyIn(BaseModel):
    """The session's daily privacy target (docs/privacy.md), calibrated to the Laplace
    scale b [kW] over its private steps per day."""

    model_config = ConfigDict(extra="forbid")
    epsilon_per_day: float = Field(description="epsilon per any 24-hour window, in (0, 1e6]")
    delta: float | None = Field(default=None, description="the target's delta, in (0, 1e-3]")
    seed: int | None = Field(default=None, ge=0, le=2**63 - 1,
                             description="reproducible noise (tests, demos): NOT private")


class LiveClockIn(BaseModel):
    """A simulated clock: session time runs ``speed`` times the wall clock from the
    instant the session started (demos, tests)."""

    model_config = ConfigDict(extra="forbid")
    speed: float = Field(description="session seconds per wall second, > 0")


class LiveSessionIn(BaseModel):
    """``POST /api/live`` (docs/live.md, The session); the service names the field of a
    bad value (422)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [LIVE_EXAMPLE]})
    fleet_id: int = Field(ge=1, le=MAX_ID, description="the stored fleet it operates")
    pv_source_id: int = Field(ge=1, le=MAX_ID, description="the PV source whose meter it "
                              "reads and whose ledger its releases spend on")
    privacy: LivePrivacyIn
    control: ControlIn = Field(default_factory=ControlIn)
    step_minutes: int = Field(default=10, ge=-(2**31), le=2**31,
                              description="step length Δ [min], 1-60, dividing a day")
    start_at: AwareDatetime | None = Field(
        default=None, description="t_0, the start of step 0 (UTC offset required), aligned "
        "to Δ; default: the next step boundary")
    steps: int | None = Field(default=None, ge=-(2**31), le=2**31,
                              description="planned length K; default one day")
    clock: LiveClockIn | None = Field(default=None,
                                      description="absent: the wall clock")
    mode: LiveMode = Field(default="shadow", description="shadow: compute and record "
                           "everything, send no command; dispatch: publish commands")
    deadline_s: float | None = Field(default=None, description="the step's decision "
                                     "deadline [s, wall] (docs/solver.md, Deadline fallback)")
    cutoff_offset_s: float | None = Field(
        default=None, description="cut-off of step k = t_k + this [s, session], from -Δ/2 "
        "to +Δ/2; default 30")
    stale_after_steps: int | None = Field(default=None, ge=-(2**31), le=2**31,
                                          description="a unit without a reading for this "
                                          "many steps is stale (default 2)")
    offline_after_steps: int | None = Field(default=None, ge=-(2**31), le=2**31,
                                            description="... and offline after this many "
                                            "(default 6)")
    command_ttl_s: float | None = Field(default=None, description="how long past its "
                                        "step's end a command stays valid [s]; default Δ")


class LiveSessionPatch(BaseModel):
    """Switch the mode, start a scheduled session now, or stop the session."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={
        "examples": [{"mode": "dispatch"}, {"stop": True}]})
    mode: LiveMode | None = None
    start: bool = Field(default=False, description="true: start a scheduled session (wall "
                        "clock, t_0 still ahead) now: t_0 moves to the step under way when "
                        "its cut-off is still ahead, else to the next boundary, and the "
                        "noise is drawn again over the new calendar (nothing was released, "
                        "nothing is spent); 409 once it has started")
    stop: bool = Field(default=False, description="true: stop the session now (it "
                       "decides nothing more; the units' last commands expire)")


class TelemetryMeterIn(BaseModel):
    valid_at: datetime = Field(description="t_k of the step whose means the row holds "
                               "(UTC offset required; a step boundary)")
    pv_kw: float
    temp_outdoor_c: float
    ghi_w_m2: float


class TelemetryBuildingIn(BaseModel):
    building_id: str
    valid_at: datetime = Field(description="the instant of the reading (UTC offset "
                               "required)")
    temp_indoor_c: float
    hvac_on: Literal[0, 1] | None = Field(default=None, description="the unit's state then")


class TelemetryIn(BaseModel):
    """The JSON form of ``POST /api/live/{id}/telemetry`` (documentation: the body is read
    by :mod:`dpflex.io.live_telemetry`, which also reads the CSV forms)."""

    model_config = ConfigDict(extra="forbid",
                              json_schema_extra={"examples": [TELEMETRY_EXAMPLE]})
    meter: list[TelemetryMeterIn] = Field(default_factory=list)
    buildings: list[TelemetryBuildingIn] = Field(default_factory=list)


LiveStatus = Literal["scheduled", "running", "stopped", "budget_exhausted", "failed"]
_UTC = "ISO 8601, UTC (session time)"


class LiveClockOut(BaseModel):
    """The session's clock (docs/live.md, Time)."""

    speed: float | None = Field(description="session seconds per wall second; None: the "
                                "wall clock")
    wall_origin: str | None = Field(description="the wall instant (ISO 8601, UTC) at which "
                                    "a simulated clock showed t_0; None: the wall clock")


class LiveSessionOut(BaseModel):
    """A session as its organisation sees it (instants are session time, UTC)."""

    model_config = ConfigDict(extra="allow")
    id: int
    fleet_id: int | None = Field(description="None once the fleet was deleted")
    fleet_name: str
    pv_source_id: int
    status: LiveStatus
    mode: LiveMode
    step_minutes: int
    start_at: str = Field(description=f"t_0, {_UTC}")
    steps: int = Field(description="planned length K")
    speed: float | None = Field(description="simulated clock: session seconds per wall "
                                "second; None: the wall clock")
    clock: LiveClockOut
    n_buildings: int
    epsilon_per_day: float | None = Field(description="the daily target")
    delta: float | None
    noise_scale_kw: float = Field(description="Laplace scale b [kW] it was calibrated to")
    epsilon_per_step: float
    steps_per_day_private: int | None
    seeded: bool = Field(description="reproducible noise: NOT private, no public link")
    control: dict[str, Any]
    deadline_s: float | None
    cutoff_offset_s: float
    stale_after_steps: int
    offline_after_steps: int
    command_ttl_s: float
    now: str = Field(description=f"the session's now, {_UTC}")
    next_step: int | None = Field(description="the next step to decide (None: none left)")
    steps_decided: int = Field(description="steps settled (decided, missed or failed)")
    has_public_link: bool
    created_at: str
    stopped_at: str | None
    error: dict[str, Any] | None


class LiveSessionCreatedOut(LiveSessionOut):
    public_url: str | None = Field(
        default=None, description="the public link (/public/live/{token}), shown this once "
        "(only the token's SHA-256 is kept); None for a seeded session")


STEP_OUT_TYPES: dict[str, Any] = {
    "valid_from": str,  # as_dict writes the datetime as ISO 8601
    "status": Literal["deciding", "decided", "missed", "failed"],
}
"""The fields of a step whose JSON type is not the service's Python type."""
STEP_DESCRIPTIONS = {
    "valid_from": f"t_k, {_UTC}",
    "decided_by": "the path: miqp, shifted or greedy",
    "fleet_power_kw": "sum of P_j u_j of the decision [kW]",
    "reference_planned_kw": "what the controller planned on for step k [kW]",
    "reference_kw": "r_k, released by step k+1 (None: not yet, or never) [kW]",
    "tracking_error_kw": "fleet_power_kw - reference_kw [kW]",
}
_STEP_FIELDS: dict[str, Any] = {
    name: (STEP_OUT_TYPES.get(name, hint), Field(description=STEP_DESCRIPTIONS.get(name)))
    for name, hint in get_type_hints(StepView).items()}
if TYPE_CHECKING:
    _StepFields = BaseModel
else:
    _StepFields = create_model("_StepFields", **_STEP_FIELDS)


class LiveStepOut(_StepFields):
    # a step of GET /api/live/{id}/steps: the fields of the service's StepView, in its
    # order, every one required (made from it: a field added there is answered here; no
    # docstring, which the OpenAPI schema would show)
    model_config = ConfigDict(extra="allow")


class LiveAlarmOut(BaseModel):
    model_config = ConfigDict(extra="allow")
    id: int
    k: int | None
    kind: str = Field(description="unit_offline, meter_silent, deadline_missed, "
                      "budget_exhausted, step_missed or step_failed")
    building_id: str | None
    detail: dict[str, Any] | None
    raised_at: str


class LiveStatusOut(BaseModel):
    model_config = ConfigDict(extra="allow")
    session_id: int
    status: LiveStatus
    mode: LiveMode
    now: str = Field(description=f"the session's now, {_UTC}")
    next_step: int | None
    next_cutoff: str | None = Field(description=f"its cut-off c_k, {_UTC}")
    steps_decided: int
    units_fresh: int | None = Field(description="as of the last decided step")
    units_stale: int | None
    units_offline: int | None
    epsilon_left_24h: float | None = Field(description="what remains of the budget in the "
                                           "24-hour window ending now on the source's ledger")
    meter_silent: bool | None
    alarms: list[LiveAlarmOut] = Field(description="the latest alarms, newest first")


class LiveCommandOut(BaseModel):
    model_config = ConfigDict(extra="allow")
    seq: int = Field(description="sequence number: ask ?since= the last one seen")
    command_id: str = Field(description="a function of (session, k, building): a step "
                            "decided twice gives the same ids")
    k: int
    building_id: str
    hvac_on: Literal[0, 1]
    valid_from: str = Field(description=f"t_k, {_UTC}")
    valid_until: str = Field(description=f"t_(k+1) + command_ttl_s, {_UTC}; a device that "
                             "hears nothing later returns to its own thermostat")


class IngestOut(BaseModel):
    accepted: int = Field(description="readings stored")
    duplicates: int = Field(description="identical repeats of stored readings (not stored "
                            "again)")
    late: int = Field(description="stored, but valid for a step already decided (never "
                      "used for that decision)")


class CommandsOut(BaseModel):
    commands: list[LiveCommandOut] = Field(description="by sequence number")
    next_since: int = Field(description="give it as ?since= to get the commands after these")
