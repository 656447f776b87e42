"""Request and response bodies (pydantic); they make the OpenAPI schema at /docs."""

from __future__ import annotations

from datetime import datetime
from typing import TYPE_CHECKING, Any, Literal, TypeAlias

from pydantic import BaseModel, ConfigDict, Field

from dpflex.core.accounting import MECHANISMS
from dpflex.core.controllers import CONTROLLERS, ControlSpec
from dpflex.core.forecast.spec import FORECASTERS
from dpflex.core.run_lifecycle import RunStatus

MAX_ID = 2_147_483_647
_CONTROL = ControlSpec()

# the core's enumerations (each defined once there) as request and response types: one
# of the names at run time (validated, listed in the OpenAPI schema), a str to mypy
if TYPE_CHECKING:
    MechanismName: TypeAlias = str
    ControllerName: TypeAlias = str
    ForecasterName: TypeAlias = str
    RunStatusName: TypeAlias = str
else:
    MechanismName = Literal[MECHANISMS]
    ControllerName = Literal[CONTROLLERS]
    ForecasterName = Literal[FORECASTERS]
    RunStatusName = Literal[tuple(s.value for s in RunStatus)]


class ErrorOut(BaseModel):
    error: str = Field(description="class of the error, e.g. InvalidFleetError")
    detail: str
    file: str | None = None
    row: int | None = Field(default=None, description="1-based data row; the header is row 0")
    column: str | None = None
    field: str | None = Field(default=None, description="request field, e.g. privacy.epsilon")


ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    code: {"model": ErrorOut, "description": text}
    for code, text in ((401, "not signed in, or the key is unknown, revoked or expired"),
                       (403, "the role or key scope does not allow this, or a cookie write "
                             "without the CSRF token or from another origin"),
                       (404, "unknown id (or another organisation's)"),
                       (409, "conflicts with the current state"),
                       (413, "request body above DPFLEX_UPLOAD_LIMIT_MB"),
                       (415, "unsupported content type"),
                       (422, "invalid file, JSON or parameter"))
}


class DuplicateOut(BaseModel):
    """The upload's content is already stored: which fleet or profile has it."""

    id: int
    name: str
    message: str


class FleetOut(BaseModel):
    id: int
    name: str
    buildings: int = Field(description="number of buildings")
    hvac_power_total_kw: float
    file_name: str | None
    sha256: str = Field(description="SHA-256 of the CSV as read")
    key: str | None = Field(description="fixed key of a built-in fleet (the demo's: 'demo')")
    created_at: datetime
    links: dict[str, str]
    fit_report: dict[str, Any] | None = Field(
        default=None, description="the fit report of a fleet fitted from thermostat "
        "telemetry (POST /api/fleets/fit), without the per-building series; shown by "
        "GET /api/fleets/{id} only")
    duplicate_of: DuplicateOut | None = Field(
        default=None, description="on upload: the organisation's fleet with the same content "
        "(the same CSV, or JSON rows that stand for it), stored before; None: new content")


class ProfileOut(BaseModel):
    id: int
    name: str
    pv_source_id: int = Field(description="the PV source whose privacy ledger its releases "
                              "spend on")
    steps: int
    step_minutes: float
    t_step_h: float
    start: str
    end: str
    has_base_load: bool
    negative_pv_clipped: int = Field(description="negative pv_kw cells clipped to 0 on read")
    pv_peak_kw: float
    file_name: str | None
    sha256: str
    key: str | None
    created_at: datetime
    utc_offset_minutes: int | None = Field(
        description="the UTC offset of the profile's first timestamp, as its file gave it "
                    "[min] (the site's offset: -300 is UTC-05:00)")
    links: dict[str, str]
    duplicate_of: DuplicateOut | None = Field(
        default=None, description="on upload: the organisation's profile with the same data "
        "(the same CSV, or JSON points that stand for it), stored before; None: new data")


class PrivacyIn(BaseModel):
    """Noise of the released reference (docs/privacy.md): a per-step ``epsilon``, or a
    daily target ``epsilon_per_day`` with ``delta`` (exactly one of the two)."""

    model_config = ConfigDict(extra="forbid")
    mechanism: MechanismName = "laplace"
    epsilon: float | None = Field(default=None, description="per-step epsilon, > 0 "
                                  "(or give epsilon_per_day)")
    epsilon_per_day: float | None = Field(
        default=None, description="daily target: epsilon per any 24-hour window, in "
        "(0, 1e6], with delta in (0, 1e-3]; the smallest noise whose 24-hour composition "
        "(privacy loss distribution) meets it is used (or give epsilon)")
    sensitivity_kw: float | None = Field(
        default=None, description="ΔQ [kW], > 0; defaults to the sensitivity of the "
        "profile's PV source and may only be larger than it")
    delta: float | None = Field(default=None, description="per-step delta (gaussian); "
                                "with epsilon_per_day the daily target's delta")
    seed: int | None = Field(default=None, ge=0, le=2**63 - 1,
                             description="reproducible numpy noise: NOT private")


class ControlIn(BaseModel):
    """Controller settings (docs/model.md, Control problem); every field has the product default."""

    model_config = ConfigDict(extra="forbid")
    controller: ControllerName = "miqp"
    horizon_steps: int = Field(default=_CONTROL.horizon_steps, ge=-(2**31), le=2**31)
    tracking_weight_per_kw2: float = _CONTROL.tracking_weight_per_kw2
    comfort_weight_per_c2: float = _CONTROL.comfort_weight_per_c2
    first_step_weight: float = _CONTROL.first_step_weight
    comfort_penalty_per_c: float = _CONTROL.comfort_penalty_per_c
    comfort_penalty_per_c2: float = _CONTROL.comfort_penalty_per_c2
    solve_time_limit_s: float = _CONTROL.solve_time_limit_s
    mip_gap: float = _CONTROL.mip_gap
    step_work_limit: int = Field(default=_CONTROL.step_work_limit, ge=-(2**63), le=2**63 - 1,
                                 description="work budget per step [sequence evaluations]")
    scip_work_limit: int = Field(default=_CONTROL.scip_work_limit, ge=-(2**63), le=2**63 - 1,
                                 description="SCIP's work per step [nodes x candidate "
                                 "sequences]; with the heuristics' budget it ends a step "
                                 "without the clock (reproducible decisions)")
    forecast: ForecasterName = Field(
        default=_CONTROL.forecast,
        description="what the controller knows of the future (docs/forecasts.md); 'perfect' "
        "is the paper's oracle assumption, not achievable; 'uploaded' uses the forecast "
        "stored with the profile; 'auto' (the default) takes, per lead, the forecaster that "
        "beat persistence on the run's own past, else persistence (docs/forecasts.md)")
    robust_margin: bool = Field(default=_CONTROL.robust_margin,
                                description="tighten the planning band by the learned "
                                "forecast error")
    value_of_information: bool = Field(default=_CONTROL.value_of_information,
                                       description="also run the same noise with 'perfect' "
                                       "(one more closed loop)")
    min_on_minutes_default: float | None = Field(
        default=_CONTROL.min_on_minutes_default,
        description="minimum on time of every compressor whose fleet row gives none [min], "
        "0-240; 0: no limit; null (default): the organisation's default "
        "(GET /api/organisation/compressor-defaults), else no limit (a hard limit; "
        "docs/model.md)")
    min_off_minutes_default: float | None = Field(
        default=_CONTROL.min_off_minutes_default,
        description="minimum off time of every compressor whose fleet row gives none [min], "
        "0-240; 0: no limit; null (default): the organisation's default, else no limit")
    deadline_s: float | None = Field(
        default=_CONTROL.deadline_s,
        description="time the MIQP may take per step [s]; a step that misses it is decided "
        "by the previous plan shifted one step, else the greedy stack, recorded per step "
        "(docs/solver.md, Deadline fallback); none: no deadline")


RUN_EXAMPLE: dict[str, Any] = {
    "fleet_id": 1, "profile_id": 1,
    "privacy": {"mechanism": "laplace", "epsilon": 0.1, "sensitivity_kw": 3.0, "seed": 7},
    "control": {"controller": "greedy", "forecast": "persistence"},
    "steps": 24,
}
"""The example body of ``POST /api/runs`` (the docs page shows it): the demo's fleet and
profile (ids 1 after ``POST /api/demo`` on a new database), the demo's epsilon and ΔQ [kW],
its first 24 steps; every OpenAPI example is posted to the API by the tests."""


class RunIn(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [RUN_EXAMPLE]})
    fleet_id: int = Field(ge=1, le=MAX_ID)
    profile_id: int = Field(ge=1, le=MAX_ID)
    privacy: PrivacyIn
    control: ControlIn = Field(default_factory=ControlIn)
    steps: int | None = Field(default=None, ge=-(2**31), le=2**31,
                              description="run only the first N steps of the profile")


class ProgressOut(BaseModel):
    step: int
    steps: int
    fraction: float


class RunOut(BaseModel):
    id: int
    status: RunStatusName
    fleet_id: int | None
    profile_id: int | None
    fleet_name: str
    profile_name: str
    n_buildings: int
    privacy: dict[str, Any]
    control: dict[str, Any]
    progress: ProgressOut
    accounting: dict[str, Any] = Field(description="privacy accounting, known before the run")
    metrics: dict[str, Any] | None
    error: dict[str, Any] | None
    attempts: int
    worker: str | None = Field(description="lease owner of a running run (host:pid:token)")
    cancel_requested: bool
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    duration_s: float | None = Field(description="finished_at - started_at [s] (None until "
                                     "the run ended)")
    heartbeat_at: datetime | None
    site_utc_offset_minutes: int | None = Field(
        default=None, description="the site's UTC offset: that of the first timestamp of "
                                  "the run's profile [min]; none once the profile is deleted")
    links: dict[str, str]


class DemoOut(BaseModel):
    created: bool
    fleet: FleetOut
    profile: ProfileOut
    privacy: dict[str, Any] = Field(description="suggested privacy settings of the demo")
    run_request: dict[str, Any] = Field(description="a POST /api/runs body for the demo")
    forecast: str = Field(description="the forecaster the suggested run uses, and why")


class HealthOut(BaseModel):
    status: str
    database: str
    queue: str
    version: str
