"""Loading the demo: store the demo fleet and profile of an organisation once, under the
key "demo" (idempotent, also when two requests race), and say what run to try.

``POST /api/demo`` and ``dpflex load-demo`` (through :func:`load_local_demo`) both call
:func:`load_demo`."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

from sqlalchemy.exc import IntegrityError

from dpflex.io.fleet_csv import fleet_to_csv
from dpflex.io.profile_csv import profile_to_csv
from dpflex.storage import accounts as account_repo
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import profiles as profile_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import FleetRow, ProfileRow

from .audit import Actor, record

DEMO_KEY = "demo"
DEMO_FLEET_NAME = "demo fleet"
DEMO_PROFILE_NAME = "demo profile"


@dataclass(frozen=True)
class DemoLoad:
    """What :func:`load_demo` found or stored.

    Attributes
    ----------
    created : whether this call stored the demo (False: it was there already)
    fleet, profile : the stored demo fleet and profile
    privacy : the suggested privacy settings of a demo run (mechanism, epsilon [-],
        sensitivity_kw [kW])
    """

    created: bool
    fleet: FleetRow
    profile: ProfileRow
    privacy: dict[str, Any]


def _stored_demo(db: Database, organisation_id: int) -> tuple[FleetRow | None, ProfileRow | None]:
    with db.read() as session:
        fleet = fleet_repo.get_fleet_by_key(
            session=session, organisation_id=organisation_id, key=DEMO_KEY
        )
        profile = profile_repo.get_profile_by_key(
            session=session, organisation_id=organisation_id, key=DEMO_KEY
        )
    return fleet, profile


def load_demo(db: Database, organisation_id: int, actor: Actor | None = None) -> DemoLoad:
    """Store the demo fleet and profile of the organisation under the key "demo" unless
    already there. When this call stores it and ``actor`` is given, the audit log records
    ``demo_loaded`` in the same transaction."""
    from dpflex.scenarios.demo import DEMO_EPSILON, DEMO_PV_PEAK_PER_BUILDING_KW

    privacy: dict[str, Any] = {
        "mechanism": "laplace",
        "epsilon": DEMO_EPSILON,
        "sensitivity_kw": DEMO_PV_PEAK_PER_BUILDING_KW,
    }
    org = organisation_id
    fleet, profile = _stored_demo(db, org)
    if fleet is not None and profile is not None:
        return DemoLoad(False, fleet, profile, privacy)
    from dpflex.scenarios.demo import demo_scenario

    demo = demo_scenario()
    privacy = {"mechanism": "laplace", "epsilon": demo.epsilon,
               "sensitivity_kw": demo.sensitivity_kw}  # fmt: skip
    fleet_provenance = {k: v for k, v in demo.manifest.items() if k != "profile"}
    now = utcnow()
    try:
        with db.write() as session:
            fleet = fleet_repo.get_fleet_by_key(session=session, organisation_id=org, key=DEMO_KEY)
            if fleet is None:
                fleet_text = fleet_to_csv(demo.fleet).encode()
                fleet = fleet_repo.create_fleet(
                    session=session, organisation_id=org, stored_bytes=len(fleet_text),
                    name=DEMO_FLEET_NAME, fleet=demo.fleet, key=DEMO_KEY,
                    sha256=hashlib.sha256(fleet_text).hexdigest(),
                    now=now, provenance=fleet_provenance,
                )  # fmt: skip
            profile = profile_repo.get_profile_by_key(
                session=session, organisation_id=org, key=DEMO_KEY
            )
            if profile is None:
                profile_text = profile_to_csv(demo.profile).encode()
                profile = profile_repo.create_profile(
                    session=session, organisation_id=org, stored_bytes=len(profile_text),
                    name=DEMO_PROFILE_NAME, profile=demo.profile, key=DEMO_KEY,
                    sha256=hashlib.sha256(profile_text).hexdigest(),
                    now=now, provenance={"profile": demo.manifest["profile"]},
                )  # fmt: skip
            if actor is not None:
                session.flush()
                record(session, actor, "demo_loaded", f"fleet {fleet.id}",
                       {"fleet_id": fleet.id, "profile_id": profile.id})  # fmt: skip
    except IntegrityError:  # another request stored it first (PostgreSQL race)
        fleet, profile = _stored_demo(db, org)
        assert fleet is not None and profile is not None
        return DemoLoad(False, fleet, profile, privacy)
    return DemoLoad(True, fleet, profile, privacy)


def load_local_demo(db: Database) -> DemoLoad:
    """:func:`load_demo` of ``Local`` (created when missing): what ``dpflex load-demo``
    stores, without a server or a user."""
    with db.write() as session:
        organisation_id = account_repo.local_organisation_id(session=session)
    return load_demo(db, organisation_id)
