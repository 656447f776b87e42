"""/api/privacy/accounting: the privacy guarantee of a run's settings before it is
launched (the same :func:`dpflex.core.privacy.privacy_accounting` a run stores: per step,
hour, day and run, and the PLD figure with its basic-composition bound per step, 24 h,
30 d and 365 d) and, given the profile, what releasing such a run would spend of the
budget and leave. A daily target (``privacy.epsilon_per_day`` with ``delta``) is
calibrated here as a run would be, over the steps of a 24-hour window."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict, Field

from dpflex.core.privacy import DEFAULT_DELTA_RUN, DailyTargetRequest, privacy_accounting
from dpflex.core.public_instants import steps_per_day_private
from dpflex.services.releases import preview_profile
from dpflex.services.run_execution import json_safe
from dpflex.services.runs import source_sensitivity_kw

from ..auth.dependencies import Reader
from ..deps import DbDep
from ..run_requests import privacy_from_request
from ..schemas import ERROR_RESPONSES, MAX_ID, PrivacyIn

router = APIRouter(prefix="/api/privacy", tags=["privacy"])

MAX_STEPS = 1_000_000


class AccountingIn(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{
        "privacy": {"mechanism": "laplace", "epsilon": 0.1, "sensitivity_kw": 3.0},
        "steps": 432, "t_step_h": 1 / 6}]})
    privacy: PrivacyIn
    steps: int = Field(ge=1, le=MAX_STEPS, description="number of steps (releases) of the run")
    t_step_h: float = Field(gt=0, le=24 * 366, description="step length [h]")
    delta_run: float | None = Field(
        default=None, gt=0, lt=1, description="delta of the whole-run (epsilon, delta) "
        f"figure and of the PLD figures (default: the daily target's delta, else "
        f"{DEFAULT_DELTA_RUN:g})")
    profile_id: int | None = Field(default=None, ge=1, le=MAX_ID,
                                   description="the run's profile: the answer then says what "
                                               "releasing the run would spend and leave")


class AccountingOut(BaseModel):
    scale_kw: float = Field(description="noise scale: Laplace b = sensitivity/epsilon, "
                                        "Gaussian sigma [kW]")
    seeded: bool = Field(description="reproducible numpy noise: NOT private")
    library: str
    accounting: dict[str, Any] = Field(
        description="every figure: epsilon_per_step/hour/day, epsilon_run_pure/approx "
        "(basic composition and zCDP), and guarantee: per_step, per_24h, per_30d and "
        "per_365d, each with epsilon_pld (privacy loss distribution, dp-accounting) and "
        "epsilon_basic (basic-composition upper bound)")
    noise_scale_kw: float = Field(description="the noise scale the run would use [kW] "
                                  "(= scale_kw)")
    epsilon_per_step: float = Field(description="the per-step epsilon the run would use")
    daily_target: dict[str, Any] | None = Field(
        default=None, description="the daily target and its calibration (epsilon_per_day, "
        "delta, steps_per_day_private, achieved_epsilon_per_day, basic_epsilon_per_day)")
    release: dict[str, Any] | None = Field(
        default=None, description="given profile_id: what a release of a run of its first "
                                  "`steps` steps would spend and leave of the budget")


@router.post("/accounting", response_model=AccountingOut, responses=ERROR_RESPONSES,
             summary="Privacy accounting of run settings (per step, hour, day, whole run)")
def post_accounting(body: AccountingIn, principal: Reader, db: DbDep) -> AccountingOut:
    default_kw = None if body.profile_id is None else source_sensitivity_kw(
        db, organisation_id=principal.organisation_id, profile_id=body.profile_id)
    request = privacy_from_request(body.privacy, default_kw)
    spec = request.calibrate(steps_per_day_private([], body.t_step_h)) if isinstance(
        request, DailyTargetRequest) else request
    accounting = privacy_accounting(spec, body.steps, body.t_step_h, body.delta_run)
    release = None if body.profile_id is None else preview_profile(
        db, principal.organisation_id, body.profile_id, spec, body.steps)
    return AccountingOut(scale_kw=spec.scale_kw, seeded=spec.seeded, library=spec.library,
                         accounting=json_safe(accounting.as_dict()), release=release,
                         noise_scale_kw=spec.scale_kw, epsilon_per_step=spec.epsilon,
                         daily_target=None if spec.daily_target is None
                         else spec.daily_target.as_dict())
