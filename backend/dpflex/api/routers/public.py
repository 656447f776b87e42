"""/public/releases/{token}: what anyone with a release's link sees, without signing in.

The token is the capability (256 random bits; the database keeps its SHA-256 only and is
asked by that hash). A page, ``.json`` and ``.csv`` show the released reference
(``timestamp, step, reference_kw``), the PV source's name, the mechanism and its epsilon
per step, hour, day (PLD and basic composition) and run, the fullest 24-hour window of the
source's ledger, and the plain-language scope; nothing else (no pv_kw, noise, fleet power, envelope,
buildings, fleet parameters, run or profile ids or names). A revoked token and one that
never existed get the same 404. Answers are not indexed (``X-Robots-Tag``), never send
the link on as a referrer, and are revalidated on every use (``no-cache`` with an ETag),
so a revocation takes effect at once even behind a cache.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse, Response

from dpflex.figures.public import public_reference_figure
from dpflex.io.release_export import release_csv, release_document, scope_text
from dpflex.services.public_releases import PublicRelease, public_release

from ..deps import DbDep
from ..errors import error_body
from ..negotiation import wants_page
from ..pages import render_page
from ..public_answers import PUBLIC_HEADERS, public_answer
from ..release_schemas import PUBLIC_RELEASES_PATH

router = APIRouter(prefix=PUBLIC_RELEASES_PATH, tags=["public"])

NOT_FOUND_DETAIL = "no such release (the link is wrong, or it was revoked)"


NOT_FOUND_TEMPLATE = "public_release_not_found.html"
"""What a browser opening a wrong or revoked link sees (the same page for both)."""
PAGE_TEMPLATE = "public_release.html"
"""The page of a release (page_templates/, every value escaped)."""


def _not_found() -> JSONResponse:
    return JSONResponse(
        error_body("NotFoundError", NOT_FOUND_DETAIL),
        status_code=404,
        headers={**PUBLIC_HEADERS, "cache-control": "no-store"},
    )


def _page_not_found(request: Request) -> Response:
    """The page route's 404: a page for a browser, the JSON error for scripts."""
    if not wants_page(request.scope):
        return _not_found()
    return Response(
        render_page(NOT_FOUND_TEMPLATE, detail=NOT_FOUND_DETAIL),
        status_code=404,
        media_type="text/html; charset=utf-8",
        headers={**PUBLIC_HEADERS, "cache-control": "no-store"},
    )


def document(row: PublicRelease) -> dict[str, Any]:
    return release_document(
        timestamps=row.timestamps,
        reference_kw=row.reference_kw,
        t_step_h=row.t_step_h,
        privacy=row.privacy,
        released_at=row.released_at.isoformat(),
    )


@router.get("/{token}.json", summary="A release's reference and privacy figures as JSON")
def public_json(token: str, request: Request, db: DbDep) -> Response:
    row = public_release(db, token)
    if row is None:
        return _not_found()
    body = json.dumps(document(row), allow_nan=False, separators=(",", ":")).encode()
    return public_answer(request, body, "application/json")


@router.get("/{token}.csv", summary="A release's reference as CSV (timestamp, step, reference_kw)")
def public_csv(token: str, request: Request, db: DbDep) -> Response:
    row = public_release(db, token)
    if row is None:
        return _not_found()
    return public_answer(
        request,
        release_csv(row.timestamps, row.reference_kw).encode(),
        "text/csv",
        {"content-disposition": 'attachment; filename="release.csv"'},
    )


def _number(value: Any, digits: int = 4) -> str:
    return "—" if value is None else f"{float(value):.{digits}g}"


def _steps(n: Any) -> str:
    return f"{n} step" if n == 1 else f"{n} steps"


def _minute_utc(row: PublicRelease) -> str:
    return row.released_at.strftime("%Y-%m-%d %H:%M UTC")


def _instant_utc(iso: str) -> str:
    """``2016-07-10T00:00:00-05:00`` -> ``2016-07-10 05:00 UTC`` (the dashboard's one rule:
    times in UTC, labelled); a stamp without an offset is taken as UTC."""
    instant = datetime.fromisoformat(iso)
    if instant.tzinfo is None:
        instant = instant.replace(tzinfo=UTC)
    return instant.astimezone(UTC).strftime("%Y-%m-%d %H:%M UTC")


def _horizon_rows(guarantee: Any) -> list[tuple[str, str]]:
    """"ε per 30 days" and "ε per 365 days" of the same noise kept up every day (PLD and
    basic composition); none for a release stored without these figures."""
    if not isinstance(guarantee, dict):
        return []
    rows = []
    for key, words in (("per_30d", "ε per 30 days"), ("per_365d", "ε per 365 days")):
        g = guarantee.get(key) or {}
        pld = g.get("epsilon_pld")
        rows.append((f"{words} (the same noise every day)",
                     (f"{_number(pld)} (PLD at δ = {_number(guarantee.get('delta'))}), "
                      if pld is not None else "")
                     + f"{_number(g.get('epsilon_basic'))} (basic composition)"))
    return rows


def page_html(row: PublicRelease, token: str) -> str:
    p = row.privacy
    doc = document(row)
    figure = public_reference_figure(
        row.timestamps,
        row.reference_kw,
        mechanism=row.mechanism,
        epsilon_per_step=float(p["epsilon_per_step"]),
    )
    label = "Laplace" if row.mechanism == "laplace" else "Gaussian"
    guarantee = (
        "pure ε-differential privacy per step"
        if row.mechanism == "laplace"
        else f"(ε, δ)-differential privacy per step, δ = {_number(p.get('delta_per_step'))}"
    )
    run_pure = p.get("epsilon_run_pure")
    delta = p.get("delta")
    window = (
        f"{_number(p.get('window_epsilon_pld'))} (PLD at δ = {_number(delta)}), "
        f"{_number(p.get('window_epsilon_basic'))} (basic composition), "
        f"{_instant_utc(str(p['window_start']))} to {_instant_utc(str(p['window_end']))}"
        if p.get("window_start") else "this release added nothing to the ledger"
    )
    facts = [
        ("PV source", str(p.get("pv_source") or "—")),
        (
            "Mechanism",
            f"{label} noise ({guarantee}), noise scale "
            f"{_number(p.get('noise_scale_kw'))} kW, sensitivity "
            f"{_number(p.get('sensitivity_kw'))} kW",
        ),
        ("ε per step (each instant)", _number(p.get("epsilon_per_step"))),
        ("ε per hour", f"{_number(p.get('epsilon_per_hour'))} ({_steps(p.get('steps_per_hour'))})"),
        (
            "ε per day (any 24 hours)",
            f"{_number(p.get('epsilon_per_day'))} (PLD at δ = {_number(delta)}), "
            f"{_number(p.get('epsilon_per_day_basic'))} (basic composition) "
            f"({_steps(p.get('steps_per_day'))})",
        ),
        *_horizon_rows(p.get("guarantee")),
        ("Fullest 24 hours of the source's ledger", window),
        (
            "ε whole series",
            (f"{_number(run_pure)} (basic composition), " if run_pure is not None else "")
            + f"{_number(p.get('epsilon_run_approx'))} at δ = "
            f"{_number(p.get('delta_run_approx'))}",
        ),
        ("Steps", f"{doc['steps']} of {row.t_step_h * 60:g} min, "
                  f"{_instant_utc(doc['start'])} to {_instant_utc(doc['end'])}"
                  + (f", {p['public_steps']} public (released as 0 without noise)"
                     if p.get("public_steps") else "")),
        ("Released", _minute_utc(row)),
    ]
    scope = scope_text(
        row.mechanism,
        float(p["epsilon_per_step"]),
        float(p["epsilon_per_day"]),
        float(p["sensitivity_kw"]),
    )
    return render_page(
        PAGE_TEMPLATE,
        facts=facts,
        scope=scope,
        note=str(p.get("protection_note") or ""),
        base=f"/public/releases/{token}",
        figure=figure,
    )


@router.get("/{token}", summary="A release's public page")
def public_page(token: str, request: Request, db: DbDep) -> Response:
    row = public_release(db, token)
    if row is None:
        return _page_not_found(request)
    return public_answer(request, page_html(row, token).encode(), "text/html; charset=utf-8")
