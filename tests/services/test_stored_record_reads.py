"""The services read a run's stored settings through the codecs: a row written in an
older shape (no mechanism, no noise scale, its public steps in the privacy record, its
tracking in the metrics column) reads as it always did."""

from __future__ import annotations

import pytest

from dpflex.services import datasets, releases
from dpflex.services import figures as figure_service
from dpflex.storage import runs as run_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.models import RunRow
from service_fixtures import operator_actor as _actor
from service_support import fleet_csv, profile_csv

OLD_PRIVACY = {"epsilon": 0.5, "sensitivity_kw": 3.0, "public_steps": {"steps": [2, 1]}}
LIVE = {"steps_done": 1, "timestamp": ["2016-07-15T00:00:00+00:00"], "run_end": None,
        "reference_kw": [1.0], "fleet_power_kw": [0.5], "pv_kw": [2.0]}


def _file(text: str) -> datasets.UploadedFile:
    return datasets.UploadedFile(name="x", data=text.encode(), file_name="x.csv")


def _old_run(db, settings, privacy, org: str = "Acme") -> RunRow:
    actor = _actor(db, org)
    fleet = datasets.store_fleet(db, settings, actor, _file(fleet_csv(3))).row
    profile = datasets.store_profile(db, settings, actor, _file(profile_csv())).row
    with db.write() as session:
        row = run_repo.create_run(session=session, fleet=fleet, profile=profile,
                                  privacy=privacy, control={"controller": "greedy"},
                                  accounting={}, steps=4, now=utcnow())
        row.metrics = {"live": LIVE}
    with db.read() as session:
        stored = run_repo.get_run(session=session, run_id=row.id)
    assert stored is not None
    return stored


def test_an_older_runs_privacy_reads_with_the_defaults(db, settings):
    run = _old_run(db, settings, OLD_PRIVACY)
    assert releases.run_noise(run) == ("laplace", pytest.approx(6.0))  # b = Delta Q / eps
    assert releases.public_steps(run) == {1, 2}
    assert releases.unreleasable_reason(run) == f"run {run.id} is queued: only a " \
        "succeeded run can be released"
    stored = figure_service.run_privacy(run)
    assert (stored.mechanism, stored.location, stored.is_seeded) == ("laplace", None, False)


def test_a_seeded_record_of_either_shape_is_not_releasable(db, settings):
    for org, privacy in (("A", {**OLD_PRIVACY, "seed": 3}),
                         ("B", {**OLD_PRIVACY, "seeded": True})):
        run = _old_run(db, settings, privacy, org)
        run.status = "succeeded"
        reason = releases.unreleasable_reason(run)
        assert reason is not None and "a seeded run is not private" in reason


def test_the_tracking_in_the_metrics_column_is_no_metric(db, settings):
    run = _old_run(db, settings, OLD_PRIVACY)
    assert run_repo.live_tracking(run) == LIVE
    tracked = figure_service.live_tracking(db, run.id, run.organisation_id)
    assert tracked.data == LIVE
