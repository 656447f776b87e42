"""/api/fleets: upload (multipart CSV or JSON), list, read, export, delete."""

from __future__ import annotations

import math
from typing import Annotated, Any

from fastapi import APIRouter, Path, Query, Request, Response
from fastapi.responses import PlainTextResponse
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile

from dpflex.core.errors import InvalidFleetError, InvalidParameterError
from dpflex.core.fleet import FLEET_COLUMNS, FLEET_NUMERIC_COLUMNS, FLEET_OPTIONAL_COLUMNS
from dpflex.core.run_lifecycle import RunStatus
from dpflex.io.fleet_csv import (
    BUILDING_ID_MAX_CHARS,
    BUILDING_ID_PATTERN,
    fleet_to_csv,
)
from dpflex.services import datasets
from dpflex.services.fleet_fits import FitJob, FitRequest, create_fit, get_fit

from ..audit import actor_of
from ..auth.dependencies import Operator, Reader
from ..deps import DbDep, FleetId, QueueDep, SettingsDep
from ..errors import UnsupportedMediaTypeError
from ..presenters import duplicate_out, fleet_out
from ..schemas import ERROR_RESPONSES, MAX_ID, FleetOut
from ..uploads import MAX_NAME_CHARS, read_upload

router = APIRouter(prefix="/api/fleets", tags=["fleets"])

_BUILDING_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {"building_id": {"type": "string", "pattern": f"^{BUILDING_ID_PATTERN}$",
                                   "maxLength": BUILDING_ID_MAX_CHARS},
                   **{c: {"type": "number"} for c in FLEET_NUMERIC_COLUMNS},
                   # optional (compressor protection); null or absent: not given
                   **{c: {"type": ["number", "null"]} for c in FLEET_OPTIONAL_COLUMNS}},
    "required": list(FLEET_COLUMNS),
}
UPLOAD_OPENAPI: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "description": "A fleet CSV (docs/formats.md) as multipart `file` with an optional "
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


def _stored_out(stored: datasets.Stored[datasets.FleetRecord]) -> FleetOut:
    out = fleet_out(stored.row)
    out.duplicate_of = duplicate_out("fleet", stored.duplicate_of, stored.row.id)
    return out


@router.post("", status_code=201, response_model=FleetOut, responses=ERROR_RESPONSES,
             openapi_extra=UPLOAD_OPENAPI, summary="Upload a fleet")
async def create_fleet(request: Request, principal: Operator, db: DbDep,
                       settings: SettingsDep) -> FleetOut:
    upload = await read_upload(request, rows_key="buildings",
                               columns=FLEET_COLUMNS + FLEET_OPTIONAL_COLUMNS,
                               error=InvalidFleetError, default_name="fleet")
    actor = actor_of(principal, request)
    return await run_in_threadpool(
        lambda: _stored_out(datasets.store_fleet(db, settings, actor, upload.file)))


FIT_OPENAPI: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "description": "Thermostat telemetry CSV (docs/formats.md) as multipart `file`, the "
                       "`profile_id` of a stored profile whose weather covers it, and "
                       "options. Validated before anything is stored.",
        "content": {"multipart/form-data": {"schema": {
            "type": "object", "required": ["file", "profile_id"],
            "properties": {
                "file": {"type": "string", "format": "binary"},
                "profile_id": {"type": "integer", "minimum": 1},
                "name": {"type": "string", "maxLength": MAX_NAME_CHARS},
                "hvac_power_kw": {"type": "number", "description": "rated electric power "
                                  "when ON of every unit [kW] (else the file's column)"},
                "cop": {"type": "number", "description": "nameplate cop of every unit"},
                "include_all": {"type": "boolean",
                                "description": "keep poorly identified buildings too"},
            }}}},
    }
}


def _form_number(form: Any, field: str, *, integer: bool = False) -> float | None:
    value = form.get(field)
    if value is None or (isinstance(value, str) and value.strip() == ""):
        return None
    if not isinstance(value, str):
        raise InvalidParameterError(field, "must be a form field, not a file")
    try:
        number = int(value) if integer else float(value)
    except ValueError:
        raise InvalidParameterError(
            field, f"must be {'an integer' if integer else 'a number'}, got {value[:40]!r}"
        ) from None
    if not math.isfinite(number) or (integer and not 1 <= number <= MAX_ID):
        raise InvalidParameterError(field, f"is out of range, got {value[:40]!r}")
    return number


def fit_out(row: FitJob) -> dict[str, Any]:
    """The job as ``GET /api/fleets/fit/{id}`` shows it."""
    done = row.status in (RunStatus.SUCCEEDED.value, RunStatus.FAILED.value)
    return {
        "id": row.id, "name": row.name, "status": row.status,
        "progress": {"buildings_fitted": row.progress_total if row.status ==
                     RunStatus.SUCCEEDED.value else row.progress_done,
                     "buildings": row.progress_total},
        "profile_id": row.profile_id, "options": row.options, "fleet_id": row.fleet_id,
        "report": row.report if done else None, "error": row.error,
        "links": {"self": f"/api/fleets/fit/{row.id}",
                  **({"fleet": f"/api/fleets/{row.fleet_id}"} if row.fleet_id else {})},
    }


@router.post("/fit", status_code=202, responses=ERROR_RESPONSES, openapi_extra=FIT_OPENAPI,
             summary="Fit a fleet from thermostat telemetry (a job)")
async def create_fleet_fit(request: Request, principal: Operator, db: DbDep,
                           settings: SettingsDep, queue: QueueDep) -> dict[str, Any]:
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type != "multipart/form-data":
        raise UnsupportedMediaTypeError(content_type, "multipart/form-data")
    form = await request.form(max_files=1, max_fields=8)
    file = form.get("file")
    if not isinstance(file, UploadFile):
        raise InvalidParameterError("file", "the multipart form needs a 'file' part holding"
                                    " the telemetry CSV")
    data = await file.read()
    profile_id = _form_number(form, "profile_id", integer=True)
    if profile_id is None:
        raise InvalidParameterError("profile_id", "the id of a stored profile is required")
    include = str(form.get("include_all") or "false").strip().lower()
    if include not in ("true", "false", "1", "0", "on", "off"):
        raise InvalidParameterError("include_all", f"must be true or false, got {include[:20]!r}")
    raw_name = form.get("name")
    name = (raw_name.strip() if isinstance(raw_name, str) and raw_name.strip()
            else (file.filename or "").removesuffix(".csv") or "fitted fleet")[:MAX_NAME_CHARS]
    req = FitRequest(data=data, file_name=file.filename or None, name=name,
                     profile_id=int(profile_id),
                     hvac_power_kw=_form_number(form, "hvac_power_kw"),
                     cop=_form_number(form, "cop"),
                     include_all=include in ("true", "1", "on"))
    row = await run_in_threadpool(
        lambda: create_fit(db=db, settings=settings, queue=queue,
                           actor=actor_of(principal, request), req=req))
    return fit_out(row)


@router.get("/fit/{fit_id}", responses=ERROR_RESPONSES,
            summary="A fleet fit job: status, progress, report, the fleet id when done")
def get_fleet_fit(fit_id: Annotated[int, Path(ge=1, le=MAX_ID)], principal: Reader,
                  db: DbDep) -> dict[str, Any]:
    return fit_out(get_fit(db, principal.organisation_id, fit_id))


@router.get("", response_model=list[FleetOut], summary="List fleets, newest first")
def list_fleets(
    principal: Reader,
    db: DbDep,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> list[FleetOut]:
    return [fleet_out(r) for r in datasets.list_fleets(
        db, principal.organisation_id, limit=limit, offset=offset)]


@router.get("/{fleet_id}", response_model=FleetOut, responses=ERROR_RESPONSES)
def get_fleet(fleet_id: FleetId, principal: Reader, db: DbDep) -> FleetOut:
    return fleet_out(datasets.get_fleet(db, principal.organisation_id, fleet_id),
                     with_fit_report=True)


@router.get("/{fleet_id}/buildings.csv", response_class=PlainTextResponse,
            responses={**ERROR_RESPONSES, 200: {"content": {"text/csv": {}}}},
            summary="The fleet as CSV (reads back bit-identically)")
def get_fleet_csv(fleet_id: FleetId, principal: Reader, db: DbDep) -> PlainTextResponse:
    fleet = datasets.load_fleet(db, principal.organisation_id, fleet_id)
    return PlainTextResponse(
        fleet_to_csv(fleet), media_type="text/csv",
        headers={"content-disposition": f'attachment; filename="fleet_{fleet_id}.csv"'},
    )


@router.delete("/{fleet_id}", status_code=204, responses=ERROR_RESPONSES,
               summary="Delete a fleet (409 while a queued or running run uses it)")
def delete_fleet(fleet_id: FleetId, principal: Operator, request: Request, db: DbDep
                 ) -> Response:
    datasets.delete_fleet(db, actor_of(principal, request), fleet_id)
    return Response(status_code=204)
