"""/api/privacy/accounting: the privacy guarantee of a run's settings before it is
launched (the same :func:`dpflex.core.privacy.privacy_accounting` a run stores) and, given
the profile, what releasing such a run would spend of the budget and leave."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict, Field

from dpflex.core.privacy import DEFAULT_DELTA_RUN, privacy_accounting
from dpflex.services.releases import preview_profile
from dpflex.services.runs import source_sensitivity_kw

from ..auth.dependencies import Reader
from ..deps import DbDep
from ..schemas import ERROR_RESPONSES, MAX_ID, PrivacyIn
from .runs import privacy_from_request

router = APIRouter(prefix="/api/privacy", tags=["privacy"])

MAX_STEPS = 1_000_000


class AccountingIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    privacy: PrivacyIn
    steps: int = Field(ge=1, le=MAX_STEPS, description="number of steps (releases) of the run")
    t_step_h: float = Field(gt=0, le=24 * 366, description="step length [h]")
    delta_run: float = Field(default=DEFAULT_DELTA_RUN, gt=0, lt=1,
                             description="delta of the whole-run (epsilon, delta) figure")
    profile_id: int | None = Field(default=None, ge=1, le=MAX_ID,
                                   description="the run's profile: the answer then says what "
                                               "releasing the run would spend and leave")


class AccountingOut(BaseModel):
    scale_kw: float = Field(description="noise scale: Laplace b = sensitivity/epsilon, "
                                        "Gaussian sigma [kW]")
    seeded: bool = Field(description="reproducible numpy noise: NOT private")
    library: str
    accounting: dict[str, Any]
    release: dict[str, Any] | None = Field(
        default=None, description="given profile_id: what a release of a run of its first "
                                  "`steps` steps would spend and leave of the budget")


@router.post("/accounting", response_model=AccountingOut, responses=ERROR_RESPONSES,
             summary="Privacy accounting of run settings (per step, hour, day, whole run)")
def post_accounting(body: AccountingIn, principal: Reader, db: DbDep) -> AccountingOut:
    default_kw = None if body.profile_id is None else source_sensitivity_kw(
        db, organisation_id=principal.organisation_id, profile_id=body.profile_id)
    spec = privacy_from_request(body.privacy, default_kw)
    accounting = privacy_accounting(spec, body.steps, body.t_step_h, body.delta_run)
    release = None if body.profile_id is None else preview_profile(
        db, principal.organisation_id, body.profile_id, spec, body.steps)
    return AccountingOut(scale_kw=spec.scale_kw, seeded=spec.seeded, library=spec.library,
                         accounting=accounting.as_dict(), release=release)
