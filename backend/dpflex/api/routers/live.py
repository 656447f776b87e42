"""/api/live: create, list, read, switch, stop and delete live sessions; feed them
telemetry; read their commands, steps and status; follow their decisions as server-sent
events (docs/live.md). The router only translates HTTP: the service
(:mod:`dpflex.services.live_sessions`) decides, and its domain errors become 404 / 409 /
422 (:mod:`dpflex.api.errors`)."""

from __future__ import annotations

import asyncio
import json
import re
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Header, Path, Query, Request, Response
from fastapi.responses import StreamingResponse
from starlette.concurrency import run_in_threadpool

from dpflex.core.errors import InvalidParameterError, InvalidTelemetryError, NotFoundError
from dpflex.io.live_telemetry import (
    LiveTelemetry,
    read_live_telemetry_csv,
    read_live_telemetry_json,
)
from dpflex.services import live_sessions as service

from ..audit import actor_of
from ..auth.dependencies import Admin, Operator, Reader
from ..deps import DbDep, SettingsDep
from ..errors import UnsupportedMediaTypeError, json_position
from ..live_schemas import (
    PUBLIC_LIVE_PATH,
    TELEMETRY_EXAMPLE,
    CommandsOut,
    IngestOut,
    LiveCommandOut,
    LiveSessionCreatedOut,
    LiveSessionIn,
    LiveSessionOut,
    LiveSessionPatch,
    LiveStatusOut,
    LiveStepOut,
    TelemetryIn,
)
from ..schemas import ERROR_RESPONSES, MAX_ID
from ..sse import HEADERS as SSE_HEADERS
from ..sse import MEDIA_TYPE as SSE_MEDIA_TYPE
from ..sse import POLL_MIN_S, sse

router = APIRouter(prefix="/api/live", tags=["live"])

SessionId = Annotated[int, Path(ge=1, le=MAX_ID, description="live session id")]
SESSION_ENDED = service.SESSION_ENDED
SESSION_EVENT_FIELDS = ("id", "status", "mode", "now", "next_step", "steps_decided")
"""What the first event of a session's stream says of it."""
STEP_DECIDING = service.STEP_DECIDING
MAX_COMMANDS = 10_000
"""Most commands one ``GET /api/live/{id}/commands`` answers (page on with next_since)."""


def session_request(body: LiveSessionIn) -> service.LiveSessionRequest:
    """The service's request for a ``POST /api/live`` body (a field left out takes the
    service's default)."""
    given = body.model_dump(include={"cutoff_offset_s", "stale_after_steps",
                                     "offline_after_steps"}, exclude_none=True)
    return service.LiveSessionRequest(
        fleet_id=body.fleet_id, pv_source_id=body.pv_source_id,
        epsilon_per_day=body.privacy.epsilon_per_day, delta=body.privacy.delta,
        seed=body.privacy.seed, control=body.control.model_dump(exclude_unset=True),
        step_minutes=body.step_minutes, start_at=body.start_at, steps=body.steps,
        speed=None if body.clock is None else body.clock.speed, mode=body.mode,
        deadline_s=body.deadline_s, command_ttl_s=body.command_ttl_s, **given)


def _out(view: service.LiveSessionView, request: Request) -> dict[str, Any]:
    """A session as the API answers it: the view, with the public link as a full URL
    (``public_url``, only in the answer to the creation) instead of its token."""
    out = view.as_dict()
    token = out.pop("public_token", None)
    if token is not None:
        out["public_url"] = f"{str(request.base_url).rstrip('/')}{PUBLIC_LIVE_PATH}/{token}"
    return out


@router.post("", status_code=201, response_model=LiveSessionCreatedOut, responses={
    **ERROR_RESPONSES,
    201: {"description": "created; `Location` is the session (`/api/live/{id}`); the "
                         "answer holds its public link (`public_url`) this once",
          "headers": {"Location": {"schema": {"type": "string"},
                                   "description": "the session's URL"}}}},
    summary="Start a live session on a stored fleet and PV source")
def create_session(body: LiveSessionIn, principal: Operator, request: Request,
                   response: Response, db: DbDep) -> dict[str, Any]:
    view = service.create_session(db, principal.organisation_id, principal.user_id,
                                  session_request(body), actor=actor_of(principal, request))
    response.headers["Location"] = f"/api/live/{view.id}"
    return _out(view, request)


@router.get("", response_model=list[LiveSessionOut], responses=ERROR_RESPONSES,
            summary="The organisation's live sessions")
def list_sessions(principal: Reader, request: Request, db: DbDep) -> list[dict[str, Any]]:
    return [_out(v, request) for v in service.list_sessions(db, principal.organisation_id)]


@router.get("/{session_id}", response_model=LiveSessionOut, responses=ERROR_RESPONSES,
            summary="A live session: its settings, clock, state and mode")
def get_session(session_id: SessionId, principal: Reader, request: Request,
                db: DbDep) -> dict[str, Any]:
    return _out(service.get_session(db, principal.organisation_id, session_id), request)


@router.patch("/{session_id}", response_model=LiveSessionOut, responses=ERROR_RESPONSES,
              summary="Switch a session between shadow and dispatch, start a scheduled "
                      "one now, or stop it")
def patch_session(session_id: SessionId, body: LiveSessionPatch, principal: Operator,
                  request: Request, db: DbDep) -> dict[str, Any]:
    if body.start:
        if body.mode is not None or body.stop:
            raise InvalidParameterError("start", "give start: true alone")
        return _out(service.start_session(db, principal.organisation_id, principal.user_id,
                                          session_id, actor=actor_of(principal, request)),
                    request)
    if body.mode is None and not body.stop:
        raise InvalidParameterError("body", "give mode ('shadow' or 'dispatch'), start: "
                                    "true or stop: true")
    view = service.update_session(db, principal.organisation_id, principal.user_id,
                                  session_id, mode=body.mode, stop=body.stop,
                                  actor=actor_of(principal, request))
    return _out(view, request)


@router.delete("/{session_id}", status_code=204, responses=ERROR_RESPONSES,
               summary="Delete a session and its records (its privacy spends stay on the "
                       "ledger)")
def delete_session(session_id: SessionId, principal: Admin, request: Request,
                   db: DbDep) -> Response:
    service.delete_session(db, principal.organisation_id, principal.user_id, session_id,
                           actor=actor_of(principal, request))
    return Response(status_code=204)


TELEMETRY_OPENAPI: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "description": "JSON `{meter, buildings}`, or a CSV file as the body (`text/csv`): "
                       "a meter file `valid_at,pv_kw,temp_outdoor_c,ghi_w_m2` or a building "
                       "file `valid_at,building_id,temp_indoor_c[,hvac_on]` (docs/live.md, "
                       "Telemetry in). Nothing is stored from a refused request.",
        "content": {
            "application/json": {"schema": TelemetryIn.model_json_schema(),
                                 "example": TELEMETRY_EXAMPLE},
            "text/csv": {"schema": {"type": "string"},
                         "example": "valid_at,building_id,temp_indoor_c,hvac_on\n"
                                    "2024-07-01T12:10:00Z,b001,23.1,1\n"},
        },
    }
}


CSV_BODY = "request body (CSV)"
_READING = re.compile(r"^(?:meter|buildings)\[(\d+)\]\.(\w+)$")


def _is_csv(content_type: str) -> bool:
    return content_type.split(";")[0].strip().lower() in ("text/csv", "application/csv")


def read_telemetry(content_type: str, raw: bytes) -> LiveTelemetry:
    """The readings of a telemetry body: JSON or CSV by its content type."""
    kind = content_type.split(";")[0].strip().lower()
    if _is_csv(kind):
        return read_live_telemetry_csv(raw, file_name=CSV_BODY)
    if kind == "application/json" or kind.endswith("+json"):
        try:
            text = raw.decode("utf-8")
            doc = json.loads(text)
        except UnicodeDecodeError as exc:
            raise InvalidParameterError("body", "the body is not UTF-8 text") from exc
        except json.JSONDecodeError as exc:
            line, column = json_position(text, exc.pos)
            raise InvalidParameterError(
                "body", f"invalid JSON at line {line}, column {column}: {exc.msg}") from exc
        except RecursionError as exc:
            raise InvalidParameterError("body", "the JSON is nested too deeply") from exc
        return read_live_telemetry_json(doc)
    raise UnsupportedMediaTypeError(kind, "application/json or text/csv")


@router.post("/{session_id}/telemetry", response_model=IngestOut, responses=ERROR_RESPONSES,
             openapi_extra=TELEMETRY_OPENAPI,
             summary="Report readings: the meter's rows and the buildings' temperatures")
async def post_telemetry(session_id: SessionId, request: Request, principal: Operator,
                         db: DbDep) -> IngestOut:
    raw = await request.body()
    content_type = request.headers.get("content-type", "")
    readings = await run_in_threadpool(read_telemetry, content_type, raw)
    try:
        result = await run_in_threadpool(
            service.ingest_telemetry, db, principal.organisation_id, session_id,
            list(readings.meter), list(readings.buildings))
    except InvalidParameterError as err:
        where = _READING.fullmatch(err.parameter)
        if where is None or not _is_csv(content_type):
            raise
        # the service names a reading by its index; a CSV file's by its row and column
        raise InvalidTelemetryError(CSV_BODY, err.detail, row=int(where[1]) + 1,
                                    column=where[2]) from None
    return IngestOut(accepted=result.accepted, duplicates=result.duplicates, late=result.late)


@router.get("/{session_id}/commands", response_model=CommandsOut, responses=ERROR_RESPONSES,
            summary="The commands published after sequence number `since` (devices poll "
                    "this)")
def get_commands(session_id: SessionId, principal: Reader, db: DbDep,
                 since: Annotated[int, Query(ge=0, le=2**62, description="the last "
                                             "sequence number seen (0: from the start)")] = 0,
                 limit: Annotated[int, Query(ge=1, le=MAX_COMMANDS)] = 1000) -> CommandsOut:
    commands, next_since = service.commands_since(db, principal.organisation_id, session_id,
                                                  since, limit)
    return CommandsOut(commands=[LiveCommandOut(**c.as_dict()) for c in commands],
                       next_since=next_since)


@router.get("/{session_id}/steps", response_model=list[LiveStepOut], responses=ERROR_RESPONSES,
            summary="Every step decided so far: tracking, the path taken, the deadline, "
                    "the units' counts")
def get_steps(session_id: SessionId, principal: Reader, db: DbDep) -> list[dict[str, Any]]:
    return [s.as_dict() for s in service.session_steps(db, principal.organisation_id,
                                                       session_id)]


@router.get("/{session_id}/status", response_model=LiveStatusOut, responses=ERROR_RESPONSES,
            summary="Now: the next step, the units fresh / stale / offline, the budget left "
                    "in 24 h, the alarms, whether the meter is silent")
def get_status(session_id: SessionId, principal: Reader, db: DbDep) -> dict[str, Any]:
    return service.session_status(db, principal.organisation_id, session_id).as_dict()


def _step_events(org: int, session_id: int, after_k: int, db: Any,
                 settled_before: int | None = None
                 ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The session and its steps settled after step ``after_k``, in order, up to the first
    still being decided; the steps are not read again while the session's count of
    settled steps is still ``settled_before``."""
    view = service.get_session(db, org, session_id).as_dict()
    if view["steps_decided"] == settled_before:
        return view, []
    settled = []
    for step in service.session_steps(db, org, session_id):
        if step.status == STEP_DECIDING:
            break
        if step.k > after_k:
            settled.append(step.as_dict())
    return view, settled


def _last_event_k(header: str | None) -> int:
    if header is None:
        return -1
    try:
        return int(header.strip())
    except ValueError:
        return -1


@router.get("/{session_id}/events", response_class=StreamingResponse, responses={
    **ERROR_RESPONSES,
    200: {"content": {"text/event-stream": {}}, "description":
          "server-sent events: first one `session` (data: id, status, mode, now, next_step, "
          "steps_decided), then one `step` (id: k; data: the step as GET .../steps lists "
          "it) per step settled, in order (from the first, or after `Last-Event-ID`), then one "
          "`end` (data: id, status; `deleted` when the session was deleted) when the session "
          "ends, and the stream closes"}},
    summary="Follow a session's decisions as server-sent events (text/event-stream)")
async def session_events(
    session_id: SessionId, principal: Reader, db: DbDep, settings: SettingsDep,
    last_event_id: Annotated[str | None, Header(description="resume after this step")] = None,
) -> StreamingResponse:
    org = principal.organisation_id
    first = await run_in_threadpool(_step_events, org, session_id, _last_event_k(last_event_id),
                                    db)
    interval_s = max(settings.heartbeat_s, POLL_MIN_S)

    async def events() -> AsyncIterator[str]:
        view, steps = first
        seen = _last_event_k(last_event_id)
        yield sse("session", {name: view[name] for name in SESSION_EVENT_FIELDS})
        while True:
            for step in steps:
                yield sse("step", step, event_id=step["k"])
                seen = max(seen, int(step["k"]))
            if view["status"] in SESSION_ENDED:
                yield sse("end", {"id": session_id, "status": view["status"]})
                return
            await asyncio.sleep(interval_s)
            try:
                view, steps = await run_in_threadpool(_step_events, org, session_id, seen, db,
                                                      view["steps_decided"])
            except NotFoundError:
                yield sse("end", {"id": session_id, "status": "deleted"})
                return

    return StreamingResponse(events(), media_type=SSE_MEDIA_TYPE, headers=SSE_HEADERS)
