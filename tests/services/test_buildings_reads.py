"""The buildings service: a fleet's buildings are paged in upload order for its
organisation only; a run's per-building record is read once it has succeeded (a queued
run is a conflict saying so) and by its organisation only."""

from __future__ import annotations

import pytest

from dpflex.core.errors import ConflictError, NotFoundError
from dpflex.core.fleet import FLEET_NUMERIC_COLUMNS, FLEET_OPTIONAL_COLUMNS
from dpflex.services import buildings as buildings_service
from dpflex.services import datasets
from dpflex.storage import runs as run_repo
from dpflex.storage.clock import utcnow
from service_fixtures import operator_actor as _actor
from service_support import fleet_csv, profile_csv


def _file(text: str) -> datasets.UploadedFile:
    return datasets.UploadedFile(name="x", data=text.encode(), file_name="x.csv")


def test_a_fleets_buildings_are_paged_for_its_organisation(db, settings):
    actor, other = _actor(db), _actor(db, "Other")
    fleet = datasets.store_fleet(db, settings, actor, _file(fleet_csv(5))).row
    page = buildings_service.fleet_buildings(db, fleet.id, actor.organisation_id, limit=2,
                                             offset=3)
    assert page.total == 5
    assert [b["position"] for b in page.buildings] == [3, 4]
    assert set(page.buildings[0]) == {"position", "building_id", *FLEET_NUMERIC_COLUMNS,
                                      *FLEET_OPTIONAL_COLUMNS}
    with pytest.raises(NotFoundError):
        buildings_service.fleet_buildings(db, fleet.id, other.organisation_id, limit=2,
                                          offset=0)


def test_a_runs_buildings_exist_once_it_has_succeeded(db, settings):
    actor, other = _actor(db), _actor(db, "Other")
    fleet = datasets.store_fleet(db, settings, actor, _file(fleet_csv(3))).row
    profile = datasets.store_profile(db, settings, actor, _file(profile_csv())).row
    with db.write() as session:
        run = run_repo.create_run(session=session, fleet=fleet, profile=profile, privacy={},
                                  control={"controller": "greedy"}, accounting={}, steps=4,
                                  now=utcnow())
    with pytest.raises(ConflictError, match=f"run {run.id} is queued: its building record "
                                            "exists once it has succeeded"):
        buildings_service.run_buildings(db, run.id, actor.organisation_id)
    with pytest.raises(NotFoundError):
        buildings_service.run_buildings(db, run.id, other.organisation_id)
