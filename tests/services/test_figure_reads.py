"""What the figure routes read, through the figures service: a run's figures exist once
it has succeeded (a queued run is a conflict saying so), a profile's series are read for
its organisation only, and a run's tracking so far is empty before its first step."""

from __future__ import annotations

import pytest

from dpflex.core.errors import ConflictError, NotFoundError
from dpflex.services import datasets
from dpflex.services import figures as figure_service
from dpflex.storage import runs as run_repo
from dpflex.storage.clock import utcnow
from service_fixtures import operator_actor as _actor
from service_support import fleet_csv, profile_csv


def _file(text: str) -> datasets.UploadedFile:
    return datasets.UploadedFile(name="x", data=text.encode(), file_name="x.csv")


def test_a_profiles_series_are_read_for_its_organisation(db, settings):
    actor, other = _actor(db), _actor(db, "Other")
    profile = datasets.store_profile(db, settings, actor, _file(profile_csv(days=1))).row
    row = figure_service.figure_profile(db, profile.id, actor.organisation_id)
    assert (row.id, row.steps) == (profile.id, 24)
    stamps, pv, temp, ghi, _base = figure_service.profile_series(db, profile.id)
    assert len(stamps) == len(pv) == len(temp) == len(ghi) == 24
    with pytest.raises(NotFoundError):
        figure_service.figure_profile(db, profile.id, other.organisation_id)
    with pytest.raises(NotFoundError):
        figure_service.profile_series(db, profile.id + 99)


def test_a_runs_figures_exist_once_it_has_succeeded_and_its_tracking_starts_empty(
        db, settings):
    actor, other = _actor(db), _actor(db, "Other")
    fleet = datasets.store_fleet(db, settings, actor, _file(fleet_csv(3))).row
    profile = datasets.store_profile(db, settings, actor, _file(profile_csv())).row
    with db.write() as session:
        run = run_repo.create_run(session=session, fleet=fleet, profile=profile, privacy={},
                                  control={"controller": "greedy"}, accounting={}, steps=4,
                                  now=utcnow())
    with pytest.raises(ConflictError, match=f"run {run.id} is queued: its figures exist "
                                            "once it has succeeded"):
        figure_service.figure_run(db, run.id, actor.organisation_id)
    tracked = figure_service.live_tracking(db, run.id, actor.organisation_id)
    assert (tracked.status, tracked.steps, tracked.data) == ("queued", 4, None)
    for read in (figure_service.figure_run, figure_service.live_tracking):
        with pytest.raises(NotFoundError):
            read(db, run.id, other.organisation_id)
