"""/api/demo: store the demo fleet and profile once (idempotent) and suggest a run."""

from __future__ import annotations

import hashlib
from typing import Any

from fastapi import APIRouter, Request
from sqlalchemy.exc import IntegrityError

from dpflex.core.controllers import ControlSpec
from dpflex.io.fleet_csv import fleet_to_csv
from dpflex.io.profile_csv import profile_to_csv
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import profiles as profile_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import FleetRow, ProfileRow

from ..audit import audit
from ..auth.dependencies import Operator
from ..deps import DbDep
from ..presenters import fleet_out, profile_out
from ..schemas import DemoOut

router = APIRouter(prefix="/api", tags=["demo"])

DEMO_KEY = "demo"
DEMO_FLEET_NAME = "demo fleet"
DEMO_PROFILE_NAME = "demo profile"


def load_demo(db: Database, organisation_id: int
              ) -> tuple[bool, FleetRow, ProfileRow, dict[str, Any]]:
    """Store the demo fleet and profile of the organisation under the key "demo" unless
    already there.

    Returns (created, fleet row, profile row, suggested privacy settings)."""
    from dpflex.scenarios.demo import DEMO_EPSILON, DEMO_PV_PEAK_PER_BUILDING_KW

    privacy = {"mechanism": "laplace", "epsilon": DEMO_EPSILON,
               "sensitivity_kw": DEMO_PV_PEAK_PER_BUILDING_KW}
    org = organisation_id
    with db.read() as session:
        fleet = fleet_repo.get_fleet_by_key(session=session, organisation_id=org, key=DEMO_KEY)
        profile = profile_repo.get_profile_by_key(session=session, organisation_id=org,
                                                  key=DEMO_KEY)
    if fleet is not None and profile is not None:
        return False, fleet, profile, privacy
    from dpflex.scenarios.demo import demo_scenario

    demo = demo_scenario()
    privacy = {"mechanism": "laplace", "epsilon": demo.epsilon,
               "sensitivity_kw": demo.sensitivity_kw}
    fleet_provenance = {k: v for k, v in demo.manifest.items() if k != "profile"}
    now = utcnow()
    try:
        with db.write() as session:
            fleet = fleet_repo.get_fleet_by_key(session=session, organisation_id=org,
                                                key=DEMO_KEY)
            if fleet is None:
                fleet_text = fleet_to_csv(demo.fleet).encode()
                fleet = fleet_repo.create_fleet(
                    session=session, organisation_id=org, stored_bytes=len(fleet_text),
                    name=DEMO_FLEET_NAME, fleet=demo.fleet, key=DEMO_KEY,
                    sha256=hashlib.sha256(fleet_text).hexdigest(),
                    now=now, provenance=fleet_provenance)
            profile = profile_repo.get_profile_by_key(session=session, organisation_id=org,
                                                      key=DEMO_KEY)
            if profile is None:
                profile_text = profile_to_csv(demo.profile).encode()
                profile = profile_repo.create_profile(
                    session=session, organisation_id=org, stored_bytes=len(profile_text),
                    name=DEMO_PROFILE_NAME, profile=demo.profile,
                    key=DEMO_KEY,
                    sha256=hashlib.sha256(profile_text).hexdigest(),
                    now=now, provenance={"profile": demo.manifest["profile"]})
    except IntegrityError:  # another request stored it first (PostgreSQL race)
        with db.read() as session:
            fleet = fleet_repo.get_fleet_by_key(session=session, organisation_id=org,
                                                key=DEMO_KEY)
            profile = profile_repo.get_profile_by_key(session=session, organisation_id=org,
                                                      key=DEMO_KEY)
        assert fleet is not None and profile is not None
        return False, fleet, profile, privacy
    return True, fleet, profile, privacy


def forecast_note(name: str) -> str:
    """What the demo's run plans on (the product default: never the paper's oracle)."""
    return (f"{name}: the default forecaster, the best realistic one dpflex bench measured; "
            "the controller sees only the past (DOMAIN section 9). Set control.forecast to "
            "'perfect' for the paper's oracle assumption (not achievable).")


@router.post("/demo", response_model=DemoOut,
             summary="Load the demo fleet and profile (idempotent) and suggest a run")
def post_demo(principal: Operator, request: Request, db: DbDep) -> DemoOut:
    created, fleet, profile, privacy = load_demo(db, principal.organisation_id)
    if created:
        with db.write() as session:
            audit(session, principal, request, "demo_loaded", f"fleet {fleet.id}",
                  {"fleet_id": fleet.id, "profile_id": profile.id})
    control = ControlSpec().as_dict()
    return DemoOut(
        created=created, fleet=fleet_out(fleet), profile=profile_out(profile),
        privacy=privacy,
        run_request={"fleet_id": fleet.id, "profile_id": profile.id, "privacy": privacy,
                     "control": control},
        forecast=forecast_note(str(control["forecast"])),
    )
