"""/api/profiles: upload (multipart CSV or JSON), list, read, export, delete."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Request, Response
from fastapi.responses import PlainTextResponse
from starlette.concurrency import run_in_threadpool

from dpflex.core.errors import InvalidProfileError
from dpflex.core.profile import PROFILE_OPTIONAL_COLUMNS, PROFILE_REQUIRED_COLUMNS
from dpflex.io.profile_csv import profile_to_csv
from dpflex.services import datasets

from ..audit import actor_of
from ..auth.dependencies import Operator, Reader
from ..deps import DbDep, ProfileId, SettingsDep
from ..presenters import duplicate_out, profile_out
from ..schemas import ERROR_RESPONSES, MAX_ID, ProfileOut
from ..uploads import MAX_NAME_CHARS, read_upload

router = APIRouter(prefix="/api/profiles", tags=["profiles"])

PROFILE_COLUMNS = (*PROFILE_REQUIRED_COLUMNS, *PROFILE_OPTIONAL_COLUMNS)
_POINT_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {"timestamp": {"type": "string", "description": "ISO 8601 with offset"},
                   **{c: {"type": "number"} for c in PROFILE_COLUMNS if c != "timestamp"}},
    "required": list(PROFILE_REQUIRED_COLUMNS),
}
UPLOAD_OPENAPI: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "description": "A profile CSV (docs/formats.md) as multipart `file` with an "
                       "optional `name` and `pv_source_id`, or JSON with one object per "
                       "step. The profile joins the PV source `pv_source_id` (default: the "
                       "organisation's default source), whose privacy ledger its releases "
                       "spend on.",
        "content": {
            "multipart/form-data": {"schema": {
                "type": "object", "required": ["file"],
                "properties": {"name": {"type": "string", "maxLength": MAX_NAME_CHARS},
                               "pv_source_id": {"type": "integer", "minimum": 1},
                               "file": {"type": "string", "format": "binary"}},
            }},
            "application/json": {"schema": {
                "type": "object", "required": ["points"],
                "properties": {"name": {"type": "string", "maxLength": MAX_NAME_CHARS},
                               "pv_source_id": {"type": "integer", "minimum": 1},
                               "points": {"type": "array", "items": _POINT_SCHEMA}},
            }},
        },
    }
}


def _stored_out(stored: datasets.Stored[datasets.ProfileRecord]) -> ProfileOut:
    out = profile_out(stored.row)
    out.duplicate_of = duplicate_out("profile", stored.duplicate_of, stored.row.id)
    return out


@router.post("", status_code=201, response_model=ProfileOut, responses=ERROR_RESPONSES,
             openapi_extra=UPLOAD_OPENAPI, summary="Upload a PV and weather profile")
async def create_profile(request: Request, principal: Operator, db: DbDep,
                         settings: SettingsDep) -> ProfileOut:
    upload = await read_upload(request, rows_key="points", columns=PROFILE_COLUMNS,
                               error=InvalidProfileError, default_name="profile")
    actor = actor_of(principal, request)
    return await run_in_threadpool(lambda: _stored_out(datasets.store_profile(
        db, settings, actor, upload.file, upload.pv_source_id)))


@router.get("", response_model=list[ProfileOut], summary="List profiles, newest first")
def list_profiles(
    principal: Reader,
    db: DbDep,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> list[ProfileOut]:
    return [profile_out(r) for r in datasets.list_profiles(
        db, principal.organisation_id, limit=limit, offset=offset)]


@router.get("/{profile_id}.csv", response_class=PlainTextResponse,
            responses={**ERROR_RESPONSES, 200: {"content": {"text/csv": {}}}},
            summary="The profile as CSV")
def get_profile_csv(profile_id: ProfileId, principal: Reader, db: DbDep) -> PlainTextResponse:
    profile = datasets.load_profile(db, principal.organisation_id, profile_id)
    return PlainTextResponse(
        profile_to_csv(profile), media_type="text/csv",
        headers={"content-disposition": f'attachment; filename="profile_{profile_id}.csv"'},
    )


@router.get("/{profile_id}", response_model=ProfileOut, responses=ERROR_RESPONSES)
def get_profile(profile_id: ProfileId, principal: Reader, db: DbDep) -> ProfileOut:
    return profile_out(datasets.get_profile(db, principal.organisation_id, profile_id))


@router.delete("/{profile_id}", status_code=204, responses=ERROR_RESPONSES,
               summary="Delete a profile (409 while a queued or running run uses it)")
def delete_profile(profile_id: ProfileId, principal: Operator, request: Request, db: DbDep
                   ) -> Response:
    datasets.delete_profile(db, actor_of(principal, request), profile_id)
    return Response(status_code=204)
