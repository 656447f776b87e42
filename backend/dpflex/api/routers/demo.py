"""/api/demo: store the demo fleet and profile once (idempotent) and suggest a run."""

from __future__ import annotations

from fastapi import APIRouter, Request

from dpflex.core.controllers import ControlSpec
from dpflex.services.demo import load_demo

from ..audit import actor_of
from ..auth.dependencies import Operator
from ..deps import DbDep
from ..presenters import fleet_out, profile_out
from ..schemas import DemoOut

router = APIRouter(prefix="/api", tags=["demo"])


def forecast_note(name: str) -> str:
    """What the demo's run plans on (the product default: never the paper's oracle)."""
    return (f"{name}: the default forecaster (per lead, the forecaster that beat "
            "persistence on the run's own past, else persistence); the controller sees only "
            "the past (docs/forecasts.md). Set control.forecast to "
            "'perfect' for the paper's oracle assumption (not achievable).")


@router.post("/demo", response_model=DemoOut,
             summary="Load the demo fleet and profile (idempotent) and suggest a run")
def post_demo(principal: Operator, request: Request, db: DbDep) -> DemoOut:
    demo = load_demo(db, principal.organisation_id, actor_of(principal, request))
    fleet, profile, privacy = demo.fleet, demo.profile, demo.privacy
    control = ControlSpec().as_dict()
    return DemoOut(
        created=demo.created, fleet=fleet_out(fleet), profile=profile_out(profile),
        privacy=privacy,
        run_request={"fleet_id": fleet.id, "profile_id": profile.id, "privacy": privacy,
                     "control": control},
        forecast=forecast_note(str(control["forecast"])),
    )
