"""/api/profiles/{id}/forecast: the operator's uploaded forecast, stored with the profile.

The file (docs/forecasts.md: ``issued_at, timestamp, pv_kw[, temp_outdoor_c, ghi_w_m2]``)
goes through the same reader as ``dpflex simulate --forecast-file``; a bad file is 422
naming file, row and column, and nothing is stored. A new upload replaces the old one.
Runs with ``control.forecast = "uploaded"`` use it.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from fastapi import APIRouter, Request, Response
from fastapi.responses import PlainTextResponse
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool

from dpflex.config import Settings
from dpflex.core.errors import InvalidForecastError
from dpflex.io.forecast_csv import (
    FORECAST_OPTIONAL_COLUMNS,
    FORECAST_REQUIRED_COLUMNS,
    forecast_to_csv,
)
from dpflex.services import datasets
from dpflex.services.audit import Actor
from dpflex.storage.database import Database
from dpflex.storage.models import ProfileForecastRow

from ..audit import actor_of
from ..auth.dependencies import Operator, Reader
from ..deps import DbDep, ProfileId, SettingsDep
from ..schemas import ERROR_RESPONSES
from ..uploads import Upload, read_upload

router = APIRouter(prefix="/api/profiles", tags=["forecasts"])

FORECAST_COLUMNS = (*FORECAST_REQUIRED_COLUMNS, *FORECAST_OPTIONAL_COLUMNS)
UPLOAD_OPENAPI: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "description": "A forecast CSV (docs/forecasts.md) as multipart `file`, or JSON "
                       "`{\"rows\": [{\"issued_at\", \"timestamp\", \"pv_kw\", ...}]}`.",
        "content": {
            "multipart/form-data": {"schema": {
                "type": "object", "required": ["file"],
                "properties": {"file": {"type": "string", "format": "binary"}},
            }},
            "application/json": {"schema": {
                "type": "object", "required": ["rows"],
                "properties": {"rows": {"type": "array", "items": {"type": "object"}}},
            }},
        },
    }
}


class ForecastOut(BaseModel):
    profile_id: int
    rows: int = Field(description="forecast rows (one per issue and target step)")
    file_name: str | None
    sha256: str = Field(description="SHA-256 of the CSV as read")
    issued_first: str
    issued_last: str
    created_at: datetime
    links: dict[str, str]


def forecast_out(row: ProfileForecastRow) -> ForecastOut:
    base = f"/api/profiles/{row.profile_id}/forecast"
    return ForecastOut(profile_id=row.profile_id, rows=row.rows, file_name=row.file_name,
                       sha256=row.sha256, issued_first=row.issued_first,
                       issued_last=row.issued_last, created_at=row.created_at,
                       links={"self": base, "csv": base + ".csv",
                              "profile": f"/api/profiles/{row.profile_id}"})


def _store(db: Database, settings: Settings, profile_id: int, upload: Upload,
           actor: Actor) -> ForecastOut:
    return forecast_out(datasets.store_forecast(db, settings, actor, profile_id, upload.file))


@router.post("/{profile_id}/forecast", status_code=201, response_model=ForecastOut,
             responses=ERROR_RESPONSES, openapi_extra=UPLOAD_OPENAPI,
             summary="Upload (or replace) the profile's forecast")
async def put_forecast(profile_id: ProfileId, request: Request, principal: Operator,
                       db: DbDep, settings: SettingsDep) -> ForecastOut:
    upload = await read_upload(request, rows_key="rows", columns=FORECAST_COLUMNS,
                               error=InvalidForecastError, default_name="forecast")
    return await run_in_threadpool(_store, db, settings, profile_id, upload,
                                  actor_of(principal, request))


@router.get("/{profile_id}/forecast", response_model=ForecastOut, responses=ERROR_RESPONSES,
            summary="The profile's uploaded forecast")
def get_forecast(profile_id: ProfileId, principal: Reader, db: DbDep) -> ForecastOut:
    return forecast_out(datasets.get_forecast(db, principal.organisation_id, profile_id))


@router.get("/{profile_id}/forecast.csv", response_class=PlainTextResponse,
            responses={**ERROR_RESPONSES, 200: {"content": {"text/csv": {}}}},
            summary="The profile's uploaded forecast as CSV (reads back identically)")
def get_forecast_csv(profile_id: ProfileId, principal: Reader, db: DbDep
                     ) -> PlainTextResponse:
    stored = datasets.load_forecast(db, principal.organisation_id, profile_id)
    text = forecast_to_csv(stored.forecast, utc_offset_of=stored.first_step)
    return PlainTextResponse(text, media_type="text/csv", headers={
        "content-disposition": f'attachment; filename="profile_{profile_id}_forecast.csv"'})


@router.delete("/{profile_id}/forecast", status_code=204, responses=ERROR_RESPONSES,
               summary="Delete the profile's forecast (409 while a queued or running run "
                       "uses the profile)")
def delete_forecast(profile_id: ProfileId, principal: Operator, request: Request,
                    db: DbDep) -> Response:
    datasets.delete_forecast(db, actor_of(principal, request), profile_id)
    return Response(status_code=204)
