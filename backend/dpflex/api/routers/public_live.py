"""/public/live/{token}: what anyone with a live session's link sees, without signing in:
the reference released so far, step by step, and public settings (docs/live.md;
docs/privacy.md). A page, ``.json``, ``.csv`` and ``/events`` (server-sent, one event per
released step).

The token is the capability, made when the session was created (a seeded session has
none) and kept as its SHA-256 only; a wrong token and a deleted session's get the same
404. Answers are not indexed and never send the link on as a referrer; the page, JSON and
CSV are revalidated on every use (``no-cache`` with an ETag), as a release's are; the
access log writes ``/public/live/[redacted]`` (:mod:`dpflex.api.serving`).
"""

from __future__ import annotations

import asyncio
import json
import re
from collections.abc import AsyncIterator
from datetime import datetime, timedelta
from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse, Response, StreamingResponse
from starlette.concurrency import run_in_threadpool

from dpflex.core.errors import NotFoundError
from dpflex.figures.public import public_reference_figure
from dpflex.io._csv import format_float, write_csv
from dpflex.services import live_sessions as service

from ..deps import DbDep, SettingsDep
from ..errors import error_body
from ..live_page import render_live_not_found, render_live_page
from ..live_schemas import PUBLIC_LIVE_PATH
from ..negotiation import wants_page
from ..public_answers import PUBLIC_HEADERS, public_answer
from ..sse import HEADERS as SSE_HEADERS
from ..sse import MEDIA_TYPE as SSE_MEDIA_TYPE
from ..sse import POLL_MIN_S, sse

router = APIRouter(prefix=PUBLIC_LIVE_PATH, tags=["public"])

_TOKEN = re.compile(r"^[A-Za-z0-9_-]{20,100}$")
NOT_FOUND_DETAIL = "no such live session (the link is wrong, or the session was deleted)"
SESSION_ENDED = service.SESSION_ENDED
CSV_COLUMNS = ("timestamp", "step", "reference_kw")

def _not_found() -> JSONResponse:
    return JSONResponse(error_body("NotFoundError", NOT_FOUND_DETAIL), status_code=404,
                        headers={**PUBLIC_HEADERS, "cache-control": "no-store"})


def _release(db: DbDep, token: str) -> service.PublicLiveRelease | None:
    if not _TOKEN.fullmatch(token):
        return None
    try:
        return service.public_live_release(db, token)
    except NotFoundError:
        return None


def _step_of(release: service.PublicLiveRelease, t: datetime) -> int:
    return int((t - release.start_at) // timedelta(minutes=release.step_minutes))


def _epsilon_per_step(release: service.PublicLiveRelease) -> float:
    """Laplace: epsilon of one step = Delta Q / b."""
    return release.sensitivity_kw / release.noise_scale_kw


def document(release: service.PublicLiveRelease) -> dict[str, Any]:
    """The link's JSON: the released reference so far and public settings."""
    return {
        "status": release.status, "step_minutes": release.step_minutes,
        "start": release.start_at.isoformat(), "steps": release.steps,
        "released_steps": len(release.reference_kw),
        "released": [{"timestamp": t.isoformat(), "step": _step_of(release, t),
                      "reference_kw": v}
                     for t, v in zip(release.timestamps, release.reference_kw, strict=True)],
        "privacy": {"mechanism": "laplace", "noise_scale_kw": release.noise_scale_kw,
                    "sensitivity_kw": release.sensitivity_kw,
                    "epsilon_per_step": _epsilon_per_step(release),
                    "epsilon_per_day": release.epsilon_per_day, "delta": release.delta},
    }


@router.get("/{token}.json", summary="A live session's released reference so far, as JSON")
def public_live_json(token: str, request: Request, db: DbDep) -> Response:
    release = _release(db, token)
    if release is None:
        return _not_found()
    body = json.dumps(document(release), allow_nan=False, separators=(",", ":")).encode()
    return public_answer(request, body, "application/json")


@router.get("/{token}.csv",
            summary="A live session's released reference so far, as CSV (timestamp, step, "
                    "reference_kw)")
def public_live_csv(token: str, request: Request, db: DbDep) -> Response:
    release = _release(db, token)
    if release is None:
        return _not_found()
    rows = [(t.isoformat(), str(_step_of(release, t)), format_float(v))
            for t, v in zip(release.timestamps, release.reference_kw, strict=True)]
    return public_answer(request, write_csv(CSV_COLUMNS, rows).encode(), "text/csv",
                         {"content-disposition": 'attachment; filename="live_release.csv"'})


def _number(value: float | None, digits: int = 4) -> str:
    return "—" if value is None else f"{float(value):.{digits}g}"


def _minute_utc(t: datetime) -> str:
    return t.strftime("%Y-%m-%d %H:%M UTC")


def page_html(release: service.PublicLiveRelease, token: str) -> str:
    eps_step = _epsilon_per_step(release)
    end = release.start_at + timedelta(minutes=release.step_minutes * release.steps)
    facts = [
        ("Status", release.status.replace("_", " ")),
        ("Steps", f"{release.steps} of {release.step_minutes} min, "
                  f"{_minute_utc(release.start_at)} to {_minute_utc(end)}"),
        ("Released so far", f"{len(release.reference_kw)} step"
                            f"{'' if len(release.reference_kw) == 1 else 's'}"
                            + (f", the last at {_minute_utc(release.timestamps[-1])}"
                               if release.timestamps else "")),
        ("Mechanism", f"Laplace noise (pure ε-differential privacy per step), noise scale "
                      f"{_number(release.noise_scale_kw)} kW, sensitivity "
                      f"{_number(release.sensitivity_kw)} kW"),
        ("ε per step (each instant)", _number(eps_step)),
        ("ε per day (any 24 hours), the session's target",
         f"{_number(release.epsilon_per_day)} at δ = {_number(release.delta)}"),
    ]
    scope = (
        "This series is an aggregator's solar PV with random noise added by a "
        "differential-privacy mechanism (pure ε-differential privacy), released one step "
        f"after each step ends. A change of up to {release.sensitivity_kw:.4g} kW in one "
        "step of the PV (the most one household can contribute) changes the probability "
        f"of anything computed from this series by a factor of at most e^ε, with "
        f"ε = {eps_step:.4g} per step and the session's target "
        f"{_number(release.epsilon_per_day)} over any 24 hours. The guarantee covers this "
        "series and whatever is computed from it alone; it says nothing about other data, "
        "such as what the grid measures.")
    figure = public_reference_figure([t.isoformat() for t in release.timestamps],
                                     release.reference_kw, mechanism="laplace",
                                     epsilon_per_step=eps_step)
    return render_live_page(base=f"/public/live/{token}", facts=facts, scope=scope,
                            figure=figure, released=len(release.reference_kw),
                            running=release.status not in SESSION_ENDED)


@router.get("/{token}/events", response_class=StreamingResponse, responses={
    200: {"content": {"text/event-stream": {}}, "description":
          "server-sent events: one `release` (id: the step; data: timestamp, step, "
          "reference_kw) per step released, in order (from the first, or after "
          "`Last-Event-ID`), then one `end` (data: status; `gone` when the link stopped "
          "answering) when the session ends, and the stream closes"}},
    summary="Follow a live session's releases as server-sent events")
async def public_live_events(token: str, request: Request, db: DbDep,
                             settings: SettingsDep) -> Response:
    first = await run_in_threadpool(_release, db, token)
    if first is None:
        return _not_found()
    try:
        after = int(request.headers.get("last-event-id", "-1").strip())
    except ValueError:
        after = -1
    interval_s = max(settings.heartbeat_s, POLL_MIN_S)

    async def events() -> AsyncIterator[str]:
        release: service.PublicLiveRelease | None = first
        seen = after
        while release is not None:
            for t, v in zip(release.timestamps, release.reference_kw, strict=True):
                k = _step_of(release, t)
                if k > seen:
                    yield sse("release", {"timestamp": t.isoformat(), "step": k,
                                          "reference_kw": v}, event_id=k)
                    seen = k
            if release.status in SESSION_ENDED:
                yield sse("end", {"status": release.status})
                return
            await asyncio.sleep(interval_s)
            release = await run_in_threadpool(_release, db, token)
        yield sse("end", {"status": "gone"})

    return StreamingResponse(events(), media_type=SSE_MEDIA_TYPE,
                             headers={**SSE_HEADERS, **PUBLIC_HEADERS})


@router.get("/{token}", summary="A live session's public page")
def public_live_page(token: str, request: Request, db: DbDep) -> Response:
    release = _release(db, token)
    if release is None:
        if not wants_page(request.scope):
            return _not_found()
        return Response(render_live_not_found(NOT_FOUND_DETAIL), status_code=404,
                        media_type="text/html; charset=utf-8",
                        headers={**PUBLIC_HEADERS, "cache-control": "no-store"})
    return public_answer(request, page_html(release, token).encode(),
                         "text/html; charset=utf-8")
