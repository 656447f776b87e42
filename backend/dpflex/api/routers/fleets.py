"""/api/fleets: upload (multipart CSV or JSON), list, read, export, delete."""

from __future__ import annotations

import hashlib
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request, Response
from fastapi.responses import PlainTextResponse
from starlette.concurrency import run_in_threadpool

from dpflex.config import Settings
from dpflex.core.errors import InvalidFleetError
from dpflex.core.fleet import FLEET_COLUMNS, FLEET_NUMERIC_COLUMNS
from dpflex.io.fleet_csv import (
    BUILDING_ID_MAX_CHARS,
    BUILDING_ID_PATTERN,
    fleet_to_csv,
    read_fleet_csv,
)
from dpflex.services.quotas import check_upload
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import runs as run_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.errors import ConflictError, NotFoundError

from ..audit import audit
from ..auth.dependencies import Operator, Reader
from ..auth.principal import Principal
from ..deps import DbDep, FleetId, SettingsDep
from ..presenters import fleet_out
from ..schemas import ERROR_RESPONSES, MAX_ID, DuplicateOut, FleetOut
from ..uploads import MAX_NAME_CHARS, Upload, read_upload

router = APIRouter(prefix="/api/fleets", tags=["fleets"])

_BUILDING_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {"building_id": {"type": "string", "pattern": f"^{BUILDING_ID_PATTERN}$",
                                   "maxLength": BUILDING_ID_MAX_CHARS},
                   **{c: {"type": "number"} for c in FLEET_NUMERIC_COLUMNS}},
    "required": list(FLEET_COLUMNS),
}
UPLOAD_OPENAPI: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "description": "A fleet CSV (DOMAIN section 6) as multipart `file` with an optional "
                       "`name` (default: the file name), or JSON with one object per "
                       "building. Both go through the same validation.",
        "content": {
            "multipart/form-data": {"schema": {
                "type": "object", "required": ["file"],
                "properties": {"name": {"type": "string", "maxLength": MAX_NAME_CHARS},
                               "file": {"type": "string", "format": "binary"}},
            }},
            "application/json": {"schema": {
                "type": "object", "required": ["buildings"],
                "properties": {"name": {"type": "string", "maxLength": MAX_NAME_CHARS},
                               "buildings": {"type": "array", "items": _BUILDING_SCHEMA}},
            }},
        },
    }
}


def _store(db: Database, settings: Settings, upload: Upload, principal: Principal,
           request: Request) -> FleetOut:
    fleet = read_fleet_csv(upload.source, file_name=upload.file_name)
    with db.write() as session:
        check_upload(session, settings, principal.organisation_id, new_bytes=len(upload.data),
                     buildings=fleet.size)
        digest = hashlib.sha256(upload.data).hexdigest()
        same = fleet_repo.first_fleet_with_sha256(
            session=session, organisation_id=principal.organisation_id, sha256=digest)
        row = fleet_repo.create_fleet(
            session=session, organisation_id=principal.organisation_id,
            stored_bytes=len(upload.data), name=upload.name, fleet=fleet,
            sha256=digest, now=utcnow(),
            file_name=upload.file_name,
        )
        audit(session, principal, request, "upload", f"fleet {row.id}",
              {"name": row.name, "buildings": row.n_buildings, "bytes": len(upload.data)})
        out = fleet_out(row)
        if same is not None:
            out.duplicate_of = DuplicateOut(
                id=same.id, name=same.name,
                message=f"fleet {same.id} ('{same.name}') has the same content; this upload "
                f"is stored again as fleet {row.id} (delete it if it was not meant)")
        return out


@router.post("", status_code=201, response_model=FleetOut, responses=ERROR_RESPONSES,
             openapi_extra=UPLOAD_OPENAPI, summary="Upload a fleet")
async def create_fleet(request: Request, principal: Operator, db: DbDep,
                       settings: SettingsDep) -> FleetOut:
    upload = await read_upload(request, rows_key="buildings", columns=FLEET_COLUMNS,
                               error=InvalidFleetError, default_name="fleet")
    return await run_in_threadpool(_store, db, settings, upload, principal, request)


@router.get("", response_model=list[FleetOut], summary="List fleets, newest first")
def list_fleets(
    principal: Reader,
    db: DbDep,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> list[FleetOut]:
    with db.read() as session:
        return [fleet_out(r) for r in fleet_repo.list_fleets(
            session=session, organisation_id=principal.organisation_id, limit=limit,
            offset=offset)]


@router.get("/{fleet_id}", response_model=FleetOut, responses=ERROR_RESPONSES)
def get_fleet(fleet_id: FleetId, principal: Reader, db: DbDep) -> FleetOut:
    with db.read() as session:
        row = fleet_repo.get_fleet(session=session, fleet_id=fleet_id,
                                   organisation_id=principal.organisation_id)
        if row is None:
            raise NotFoundError("fleet", fleet_id)
        return fleet_out(row)


@router.get("/{fleet_id}/buildings.csv", response_class=PlainTextResponse,
            responses={**ERROR_RESPONSES, 200: {"content": {"text/csv": {}}}},
            summary="The fleet as CSV (reads back bit-identically)")
def get_fleet_csv(fleet_id: FleetId, principal: Reader, db: DbDep) -> PlainTextResponse:
    with db.read() as session:
        if fleet_repo.get_fleet(session=session, fleet_id=fleet_id,
                                organisation_id=principal.organisation_id) is None:
            raise NotFoundError("fleet", fleet_id)
        fleet = fleet_repo.load_fleet(session=session, fleet_id=fleet_id)
    return PlainTextResponse(
        fleet_to_csv(fleet), media_type="text/csv",
        headers={"content-disposition": f'attachment; filename="fleet_{fleet_id}.csv"'},
    )


@router.delete("/{fleet_id}", status_code=204, responses=ERROR_RESPONSES,
               summary="Delete a fleet (409 while a queued or running run uses it)")
def delete_fleet(fleet_id: FleetId, principal: Operator, request: Request, db: DbDep
                 ) -> Response:
    with db.write() as session:
        if fleet_repo.get_fleet(session=session, fleet_id=fleet_id, for_update=True,
                                organisation_id=principal.organisation_id) is None:
            raise NotFoundError("fleet", fleet_id)
        active = run_repo.active_run_ids(session=session, fleet_id=fleet_id)
        if active:
            raise ConflictError(
                f"fleet {fleet_id} is used by queued or running run(s) "
                f"{', '.join(map(str, active))}: cancel them or wait until they finish")
        fleet_repo.delete_fleet(session=session, fleet_id=fleet_id)
        audit(session, principal, request, "delete", f"fleet {fleet_id}")
    return Response(status_code=204)
