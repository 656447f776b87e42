"""/api/pv-sources: the organisation's PV sources (everyone reads them; only an admin
creates or changes one, above all its sensitivity Delta Q, which every release of the
source is accounted against), and a source's privacy ledger."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Request
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field

from dpflex.services import pv_sources as service
from dpflex.services import releases as release_service

from ..audit import actor_of
from ..auth.dependencies import Admin, Reader
from ..deps import DbDep
from ..release_presenters import ledger_body
from ..schemas import ERROR_RESPONSES, MAX_ID

router = APIRouter(prefix="/api/pv-sources", tags=["pv-sources"])

SourceId = Annotated[int, Path(ge=1, le=MAX_ID, description="PV source id")]


class PvSourceIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(description="unique within the organisation")
    sensitivity_kw: float | None = Field(
        default=None, description="ΔQ: the most one household can change the source's PV "
        "in one step [kW]; unset: nothing of the source can be released")
    latitude: float | None = Field(default=None, description="[degrees], in [-90, 90]; "
                                   "with longitude")
    longitude: float | None = Field(default=None, description="[degrees], in [-180, 180]; "
                                    "with latitude")


class PvSourcePatch(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str | None = None
    sensitivity_kw: float | None = Field(
        default=None, description="ΔQ [kW]: may be raised; lowered only while no release "
        "exists on the source")
    latitude: float | None = None
    longitude: float | None = None


class PvSourceOut(BaseModel):
    id: int
    name: str
    sensitivity_kw: float | None = Field(description="ΔQ [kW]; None: not set, no releases")
    latitude: float | None
    longitude: float | None
    is_default: bool = Field(description="profiles join it unless they name another")
    releasable: bool = Field(description="its ΔQ is set")
    releases: int = Field(description="releases spent on its ledger (revoked ones too)")
    created_at: str


@router.get("", response_model=list[PvSourceOut], summary="The organisation's PV sources")
def list_sources(principal: Reader, db: DbDep) -> list[dict[str, Any]]:
    return service.list_sources(db, principal.organisation_id)


@router.post("", status_code=201, response_model=PvSourceOut, responses=ERROR_RESPONSES,
             summary="Declare a PV source (admins only)")
def create_source(body: PvSourceIn, principal: Admin, request: Request, db: DbDep
                  ) -> dict[str, Any]:
    return service.create_source(db, actor_of(principal, request), name=body.name,
                                 sensitivity_kw=body.sensitivity_kw, latitude=body.latitude,
                                 longitude=body.longitude)


@router.get("/{source_id}", response_model=PvSourceOut, responses=ERROR_RESPONSES,
            summary="One PV source")
def get_source(source_id: SourceId, principal: Reader, db: DbDep) -> dict[str, Any]:
    return service.get_source(db, principal.organisation_id, source_id)


@router.patch("/{source_id}", response_model=PvSourceOut, responses=ERROR_RESPONSES,
              summary="Change a PV source (admins only; ΔQ may be raised, lowered only "
              "while it has no releases)")
def patch_source(source_id: SourceId, body: PvSourcePatch, principal: Admin, request: Request,
                 db: DbDep) -> dict[str, Any]:
    changes = {k: getattr(body, k) for k in body.model_fields_set}
    return service.update_source(db, actor_of(principal, request), source_id, changes)


@router.get("/{source_id}/ledger", responses=ERROR_RESPONSES,
            summary="The privacy ledger of a PV source: composed epsilon per 24-hour window "
            "against the budget, one mark per release")
def get_source_ledger(source_id: SourceId, principal: Reader, db: DbDep) -> JSONResponse:
    return JSONResponse(ledger_body(release_service.source_ledger(
        db, source_id, principal.organisation_id)))
