"""/api/runs/{id}/releases, /api/releases, /api/profiles/{id}/ledger: publish a run's
reference behind a public link within the organisation's privacy budget, list and
revoke releases, the realised-noise audit of a release, the ledger of a profile's PV
source."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query, Request, Response
from fastapi.responses import JSONResponse

from dpflex.core.realised_noise import SCOPE_SENTENCE
from dpflex.figures.audit import realised_noise_figure
from dpflex.services import releases as service

from ..audit import actor_of
from ..auth.dependencies import Operator, Reader
from ..deps import DbDep, ProfileId, RunId
from ..release_presenters import ledger_body, release_out
from ..release_schemas import PUBLIC_RELEASES_PATH, ReleaseCreatedOut, ReleaseOut
from ..schemas import ERROR_RESPONSES, MAX_ID

router = APIRouter(prefix="/api", tags=["releases"])

ReleaseId = Annotated[int, Path(ge=1, le=MAX_ID, description="release id")]


def public_url(base_url: str, token: str) -> str:
    """The public link of a release: ``base_url`` (where the API is served), the public
    release page's path and the token."""
    return f"{base_url.rstrip('/')}{PUBLIC_RELEASES_PATH}/{token}"


@router.post(
    "/runs/{run_id}/releases",
    status_code=201,
    response_model=ReleaseCreatedOut,
    responses=ERROR_RESPONSES,
    summary="Publish a succeeded, unseeded run's reference (spends privacy budget; "
    "the link is in this answer only)",
)
def create_release(
    run_id: RunId, principal: Operator, request: Request, db: DbDep
) -> ReleaseCreatedOut:
    new = service.create_release(db, run_id, actor_of(principal, request))
    return ReleaseCreatedOut(
        **release_out(new.row, str(new.row.spend.get("pv_source", ""))).model_dump(),
        token=new.token, url=public_url(str(request.base_url), new.token),
        budget=new.budget,
    )


@router.get(
    "/runs/{run_id}/releases/preview",
    responses=ERROR_RESPONSES,
    summary="What releasing this run would spend and leave (nothing is released)",
)
def preview_release(run_id: RunId, principal: Reader, db: DbDep) -> JSONResponse:
    return JSONResponse(service.preview_run(db, run_id, principal.organisation_id))


@router.get(
    "/releases",
    response_model=list[ReleaseOut],
    summary="The organisation's releases, newest first",
)
def list_releases(
    principal: Reader,
    db: DbDep,
    run_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> list[ReleaseOut]:
    rows = service.list_releases(db, principal.organisation_id, limit=limit, offset=offset,
                                 run_id=run_id)
    return [release_out(r, name) for r, name in rows]


@router.get(
    "/releases/{release_id}",
    response_model=ReleaseOut,
    responses=ERROR_RESPONSES,
    summary="One release",
)
def get_release(release_id: ReleaseId, principal: Reader, db: DbDep) -> ReleaseOut:
    return release_out(*service.get_release(db, release_id, principal.organisation_id))


@router.delete(
    "/releases/{release_id}",
    status_code=204,
    responses=ERROR_RESPONSES,
    summary="Revoke a release's public link (its epsilon stays spent)",
)
def revoke_release(
    release_id: ReleaseId, principal: Operator, request: Request, db: DbDep
) -> Response:
    service.revoke(db, release_id, actor_of(principal, request))
    return Response(status_code=204)


@router.get(
    "/releases/{release_id}/audit",
    responses=ERROR_RESPONSES,
    summary="Realised-noise audit of a release (private: what the grid sees against "
    "the released noise)",
)
def get_release_audit(release_id: ReleaseId, principal: Operator, db: DbDep) -> JSONResponse:
    made = service.release_audit(db, release_id, principal.organisation_id)
    return JSONResponse(
        {
            "release_id": made.row.id,
            "run_id": made.row.run_id,
            "scope": SCOPE_SENTENCE,
            "figures": made.audit.figures(),
            "figure": realised_noise_figure(made.timestamps, made.audit),
        }
    )


@router.get(
    "/profiles/{profile_id}/ledger",
    responses=ERROR_RESPONSES,
    summary="The privacy ledger of a profile's PV source: composed epsilon per 24-hour "
    "window against the budget, one mark per release",
)
def get_profile_ledger(profile_id: ProfileId, principal: Reader, db: DbDep) -> JSONResponse:
    ledger = service.profile_ledger(db, profile_id, principal.organisation_id)
    return JSONResponse({"profile_id": profile_id, **ledger_body(ledger)})
