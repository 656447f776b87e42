"""/api/runs: create (queued, 202), list, read, cancel, exports, delete."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Iterator
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request, Response
from fastapi.responses import PlainTextResponse, StreamingResponse
from starlette.concurrency import run_in_threadpool

from dpflex.core.controllers import ControlSpec
from dpflex.core.errors import (
    InvalidParameterError,
    NotFoundError,
    PrivacyParameterError,
)
from dpflex.core.privacy import DailyTargetRequest, PrivacySpec
from dpflex.io.run_export import (
    forecasts_csv_from_arrays,
    iter_buildings_csv,
    timeseries_csv_from_columns,
)
from dpflex.services import runs as run_service
from dpflex.storage.clock import utcnow
from dpflex.storage.models import RunRow, RunStatus

from ..audit import actor_of
from ..auth.dependencies import Operator, Reader
from ..deps import DbDep, QueueDep, RunId, SettingsDep
from ..presenters import run_out
from ..schemas import (
    ERROR_RESPONSES,
    MAX_ID,
    ControlIn,
    ControllerName,
    ForecasterName,
    PrivacyIn,
    RunIn,
    RunOut,
    RunStatusName,
)
from ..sse import HEADERS as SSE_HEADERS
from ..sse import MEDIA_TYPE as SSE_MEDIA_TYPE
from ..sse import POLL_MIN_S, sse

router = APIRouter(prefix="/api/runs", tags=["runs"])

_CSV = {**ERROR_RESPONSES, 200: {"content": {"text/csv": {}}}}


def privacy_from_request(body: PrivacyIn, default_sensitivity_kw: float | None = None
                         ) -> PrivacySpec | DailyTargetRequest:
    """A per-step spec, or a daily target the run service calibrates (exactly one of
    ``epsilon`` and ``epsilon_per_day``; errors name ``privacy.<field>``);
    ``sensitivity_kw`` defaults to ``default_sensitivity_kw`` (the profile's PV source's
    Delta Q)."""
    if (body.epsilon is None) == (body.epsilon_per_day is None):
        raise InvalidParameterError(
            "privacy.epsilon" if body.epsilon is None else "privacy.epsilon_per_day",
            "give exactly one of epsilon (per step) and epsilon_per_day (daily target, "
            "with delta)")
    sensitivity = body.sensitivity_kw if body.sensitivity_kw is not None \
        else default_sensitivity_kw
    if sensitivity is None:
        raise PrivacyParameterError(
            "privacy.sensitivity_kw", "is required while the profile's PV source has no "
            "sensitivity set (an admin sets it: PATCH /api/pv-sources/{id})")
    try:
        if body.epsilon_per_day is not None:
            if body.delta is None:
                raise InvalidParameterError(
                    "delta", "a daily target needs its delta, in (0, 1e-3]")
            return DailyTargetRequest(epsilon_per_day=body.epsilon_per_day, delta=body.delta,
                                      sensitivity_kw=sensitivity,
                                      mechanism=body.mechanism, seed=body.seed)
        assert body.epsilon is not None  # exactly one of the two, checked above
        return PrivacySpec(mechanism=body.mechanism, epsilon=body.epsilon,
                           sensitivity_kw=sensitivity, delta=body.delta, seed=body.seed)
    except InvalidParameterError as err:
        raise type(err)(f"privacy.{err.parameter}", err.detail) from err


def control_from_request(body: ControlIn) -> ControlSpec:
    try:
        return ControlSpec(**body.model_dump())
    except InvalidParameterError as err:
        raise type(err)(f"control.{err.parameter}", err.detail) from err


@router.post("", status_code=202, response_model=RunOut, responses={
    **ERROR_RESPONSES,
    202: {"description": "queued; `Location` is the run (`/api/runs/{id}`)",
          "headers": {"Location": {"schema": {"type": "string"},
                                   "description": "the run's URL"}}}},
    summary="Queue a run")
def create_run(body: RunIn, principal: Operator, request: Request, response: Response,
               db: DbDep, queue: QueueDep, settings: SettingsDep) -> RunOut:
    default_kw = run_service.source_sensitivity_kw(
        db, organisation_id=principal.organisation_id, profile_id=body.profile_id)
    row = run_service.create_run(
        db=db, settings=settings, queue=queue, actor=actor_of(principal, request),
        fleet_id=body.fleet_id, profile_id=body.profile_id,
        privacy=privacy_from_request(body.privacy, default_kw),
        control=control_from_request(body.control), steps=body.steps)
    response.headers["Location"] = f"/api/runs/{row.id}"
    return _out(run_service.view(db, row))


TOTAL_HEADER = "X-Total-Count"


@router.get("", response_model=list[RunOut], summary="List runs: filter, sort, page", responses={
    200: {"description": f"the page of runs; the `{TOTAL_HEADER}` header holds how many "
                         "runs match the filters (all pages)",
          "headers": {TOTAL_HEADER: {"schema": {"type": "integer"},
                                     "description": "runs matching the filters"}}}})
def list_runs(  # noqa: PLR0913  one parameter per query parameter of GET /api/runs
    principal: Reader,
    db: DbDep,
    response: Response,
    status: Annotated[RunStatusName | None, Query(description="only runs in this status")
                      ] = None,
    fleet_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="only runs of this "
                                          "fleet")] = None,
    profile_id: Annotated[int | None, Query(ge=1, le=MAX_ID, description="only runs of "
                                            "this profile")] = None,
    controller: Annotated[ControllerName | None, Query(description="only runs of this "
                                                       "controller")] = None,
    forecaster: Annotated[ForecasterName | None, Query(description="only runs that planned "
                                                       "on this forecaster")] = None,
    sort: Annotated[Literal["created", "duration", "rmse"], Query(
        description="created (run id), duration (finished - started) [s] or rmse (tracking "
                    "RMSE over all steps) [kW]; runs without one come last")] = "created",
    order: Annotated[Literal["asc", "desc"], Query()] = "desc",
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> list[RunOut]:
    where = run_service.RunFilter(
        organisation_id=principal.organisation_id, status=status, fleet_id=fleet_id,
        profile_id=profile_id, controller=controller, forecaster=forecaster)
    views, total = run_service.list_runs(db, where, sort=sort, descending=order == "desc",
                                         limit=limit, offset=offset)
    response.headers[TOTAL_HEADER] = str(total)
    return [_out(v) for v in views]


def _out(run: run_service.RunView) -> RunOut:
    """The run as the API answers it, with its site's UTC offset."""
    return run_out(run.row, run.site_utc_offset_minutes)


@router.get("/{run_id}", response_model=RunOut, responses=ERROR_RESPONSES,
            summary="Status, progress, privacy accounting, metrics and error of a run")
def get_run(run_id: RunId, principal: Reader, db: DbDep) -> RunOut:
    return _out(run_service.read_run(db, principal.organisation_id, run_id))


RUN_ENDED = ("succeeded", "failed", "cancelled")
EVENTS_POLL_MIN_S = POLL_MIN_S
"""The event stream reads the run at most this often [s] (and at least once a heartbeat)."""


def _progress_event(row: RunRow) -> dict[str, Any]:
    started = row.started_at
    end = row.finished_at or utcnow()
    elapsed = None if started is None else round(max(0.0, (end - started).total_seconds()), 1)
    return {"run_id": row.id, "status": row.status, "step": row.progress_step,
            "steps": row.steps, "elapsed_s": elapsed, "cancel_requested": row.cancel_requested}


@router.get("/{run_id}/events", response_class=StreamingResponse, responses={
    **ERROR_RESPONSES,
    200: {"content": {"text/event-stream": {}}, "description":
          "server-sent events: `progress` (data: run_id, status, step, steps, elapsed_s, "
          "cancel_requested) whenever one of them changes, then one `end` (the same fields, "
          "the final status; `status` 'deleted' when the run was deleted meanwhile), and the "
          "stream closes"}},
    summary="Follow a run: its progress and end as server-sent events (text/event-stream)")
async def run_events(run_id: RunId, principal: Reader, db: DbDep,
                     settings: SettingsDep) -> StreamingResponse:
    org = principal.organisation_id
    first = await run_in_threadpool(run_service.get_run, db, org, run_id)
    interval_s = max(settings.heartbeat_s, EVENTS_POLL_MIN_S)

    async def events() -> AsyncIterator[str]:
        row, last = first, None
        while True:
            now = _progress_event(row)
            if row.status in RUN_ENDED:
                if now != last:
                    yield sse("progress", now)
                yield sse("end", now)
                return
            if now != last:
                yield sse("progress", now)
                last = now
            await asyncio.sleep(interval_s)
            try:
                row = await run_in_threadpool(run_service.get_run, db, org, run_id)
            except NotFoundError:
                yield sse("end", {**now, "status": "deleted"})
                return

    return StreamingResponse(events(), media_type=SSE_MEDIA_TYPE, headers=SSE_HEADERS)


@router.post("/{run_id}/cancel", response_model=RunOut, responses={
    **ERROR_RESPONSES, 202: {"model": RunOut, "description": "cancel requested; the worker "
                             "stops before its next control step"}},
    summary="Cancel a queued (at once) or running (cooperatively) run")
def cancel_run(run_id: RunId, principal: Operator, request: Request, db: DbDep,
               response: Response) -> RunOut:
    run, status = run_service.cancel_run(db, actor_of(principal, request), run_id)
    response.status_code = 202 if status == RunStatus.RUNNING.value else 200
    return _out(run)


@router.delete("/{run_id}", status_code=204, responses=ERROR_RESPONSES,
               summary="Delete a finished run and its results")
def delete_run(run_id: RunId, principal: Operator, request: Request, db: DbDep) -> Response:
    run_service.delete_run(db, actor_of(principal, request), run_id)
    return Response(status_code=204)


@router.get("/{run_id}/timeseries.csv", response_class=PlainTextResponse, responses=_CSV,
            summary="timeseries.csv, as `dpflex simulate` writes it")
def get_timeseries_csv(run_id: RunId, principal: Reader, db: DbDep) -> PlainTextResponse:
    result = run_service.run_result(db, principal.organisation_id, run_id, ["timeseries"])
    return PlainTextResponse(
        timeseries_csv_from_columns(result["timeseries"]), media_type="text/csv",
        headers={"content-disposition": f'attachment; filename="run_{run_id}_timeseries.csv"'},
    )


@router.get("/{run_id}/buildings.csv", response_class=StreamingResponse, responses=_CSV,
            summary="buildings.csv (one row per building per step), streamed")
def get_buildings_csv(run_id: RunId, principal: Reader, db: DbDep) -> StreamingResponse:
    record = run_service.building_record(db, principal.organisation_id, run_id)
    chunks: Iterator[str] = iter_buildings_csv(
        record.timestamps, record.building_ids, record.hvac_on, record.temp_indoor_c)
    return StreamingResponse(
        chunks, media_type="text/csv",
        headers={"content-disposition": f'attachment; filename="run_{run_id}_buildings.csv"'},
    )


@router.get("/{run_id}/forecasts.csv", response_class=PlainTextResponse, responses=_CSV,
            summary="forecasts.csv (what the controller was told), as `dpflex simulate` "
                    "writes it")
def get_forecasts_csv(run_id: RunId, principal: Reader, db: DbDep) -> PlainTextResponse:
    fc = run_service.recorded_forecasts(db, principal.organisation_id, run_id)
    text = forecasts_csv_from_arrays(fc.timestamps, fc.pv_kw, fc.temp_outdoor_c, fc.ghi_w_m2)
    return PlainTextResponse(text, media_type="text/csv", headers={
        "content-disposition": f'attachment; filename="run_{run_id}_forecasts.csv"'})


@router.get("/{run_id}/manifest.json", responses={
    **ERROR_RESPONSES, 200: {"content": {"application/json": {}}}},
    summary="manifest.json, as `dpflex simulate` writes it")
def get_manifest_json(run_id: RunId, principal: Reader, db: DbDep) -> Response:
    result = run_service.run_result(db, principal.organisation_id, run_id, ["manifest_json"])
    return Response(result["manifest_json"], media_type="application/json")
