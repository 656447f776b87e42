"""A fleet fit whose worker died (docs/architecture.md: leases and the reaper): the fit
job holds a lease like a run; the reaper puts a running fit whose worker process is gone,
or whose lease expired, back on the queue, and fails it with the reason once it has used
``max_attempts``; a live worker's fit is left alone; a worker that lost its lease writes
nothing; a fit the reaper re-queued is then fitted by the next worker."""

from __future__ import annotations

import functools
import os
import subprocess
import sys

from dpflex.core.fit.synthetic import simulate_telemetry
from dpflex.core.fleet_gen import generate_fleet
from dpflex.io.telemetry_csv import read_telemetry_csv, telemetry_to_csv
from dpflex.scenarios.measured import measured_profile
from dpflex.services.fleet_fits import process_fit
from dpflex.storage import accounts as account_repo
from dpflex.storage import fleet_fits as fit_repo
from dpflex.storage import profiles as profile_repo
from dpflex.storage.clock import utcnow
from dpflex.worker.reaper import reap_once


@functools.lru_cache(maxsize=1)
def _inputs():
    profile = measured_profile(weather_site="greensboro", start="07-08", days=3,
                               t_step_min=5, n_buildings=2).profile
    fleet = generate_fleet(2, seed=21, spread=0.15)
    return profile, telemetry_to_csv(simulate_telemetry(fleet, profile, seed=4)).encode()


def _fit_job(db) -> int:
    profile, telemetry = _inputs()
    now = utcnow()
    with db.write() as s:
        org, _ = account_repo.get_or_create_organisation(session=s, name="Fitters", now=now)
        p = profile_repo.create_profile(session=s, organisation_id=org.id, name="weather",
                                        profile=profile, sha256="0" * 64, now=now)
        row = fit_repo.create_fit(session=s, organisation_id=org.id, name="fitted",
                                  file_name="t.csv", sha256="1" * 64, telemetry=telemetry,
                                  profile_id=p.id, options={}, now=now,
                                  buildings=len(read_telemetry_csv(telemetry)))
        return row.id


def _dead_owner() -> str:
    """The owner id of a worker process of this host that has exited."""
    child = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                           capture_output=True, text=True, check=True)
    return f"{os.uname().nodename}:{int(child.stdout)}:dead"


def _claim(db, fit_id: int, owner: str, lease_s: float = 3600.0) -> None:
    with db.write() as s:
        assert fit_repo.claim_fit(session=s, fit_id=fit_id, owner=owner, now=utcnow(),
                                  lease_s=lease_s)


def _row(db, fit_id: int):
    with db.read() as s:
        row = fit_repo.get_fit(session=s, fit_id=fit_id)
        assert row is not None
        s.expunge(row)
        return row


def test_a_fit_whose_worker_died_is_requeued_then_failed_with_the_reason(db, queue, settings):
    fit_id = _fit_job(db)
    queue.flush()
    for attempt in range(1, settings.max_attempts + 1):
        # a worker claims it (its lease an hour long) and dies mid-fit
        _claim(db, fit_id, _dead_owner())
        assert _row(db, fit_id).status == "running"
        report = reap_once(db=db, queue=queue, settings=settings)
        row = _row(db, fit_id)
        assert row.attempts == attempt
        if attempt < settings.max_attempts:
            assert report.fits_requeued == [fit_id] and row.status == "queued"
            assert row.lease_owner is None and row.telemetry is not None
            assert queue.pending_count() == 1  # enqueued again
            queue.flush()
    assert report.fits_failed == [fit_id]
    assert row.status == "failed" and row.finished_at is not None
    assert row.error["error"] == "WorkerLostError"
    assert f"stopped {settings.max_attempts} times" in row.error["detail"]
    assert row.telemetry is None


def test_a_fit_whose_lease_expired_is_requeued_and_a_live_one_is_left_alone(db, queue,
                                                                             settings):
    expired, live = _fit_job(db), _fit_job(db)
    _claim(db, expired, "another-host:1:x", lease_s=-1.0)  # its heartbeat stopped
    _claim(db, live, f"{os.uname().nodename}:{os.getpid()}:me")  # this process: alive
    queue.flush()
    report = reap_once(db=db, queue=queue, settings=settings)
    assert report.fits_requeued == [expired] and report.fits_failed == []
    assert _row(db, expired).status == "queued"
    assert _row(db, live).status == "running"


def test_a_queued_fit_whose_message_was_lost_is_enqueued_again(db, queue, settings):
    fit_id = _fit_job(db)
    queue.flush()  # the message is lost (the queue was down when the API enqueued)
    reap_once(db=db, queue=queue, settings=settings.model_copy(update={"orphan_after_s": 0.0}))
    assert queue.pending_count() == 1 and _row(db, fit_id).status == "queued"
    status = process_fit(db=db, fit_id=fit_id, owner=f"{os.uname().nodename}:1:w",
                         lease_s=settings.lease_s, heartbeat_s=settings.heartbeat_s)
    assert status == "succeeded"


def test_a_worker_that_lost_its_lease_writes_nothing_and_the_next_worker_fits_it(db, queue,
                                                                               settings):
    fit_id = _fit_job(db)
    _claim(db, fit_id, _dead_owner())
    reap_once(db=db, queue=queue, settings=settings)
    # the dead worker's late write (had it only frozen) is refused: the lease is gone
    with db.write() as s:
        assert not fit_repo.finish_fit(session=s, fit_id=fit_id, status="failed",
                                       now=utcnow(), owner="whoever:1:old",
                                       error={"error": "late"})
    assert _row(db, fit_id).status == "queued"
    status = process_fit(db=db, fit_id=fit_id, owner=f"{os.uname().nodename}:1:next",
                         lease_s=settings.lease_s, heartbeat_s=settings.heartbeat_s)
    assert status == "succeeded"
    row = _row(db, fit_id)
    assert row.status == "succeeded" and row.report is not None and row.attempts == 2
    assert row.lease_owner is None
    assert process_fit(db=db, fit_id=fit_id, owner="x:1:y", lease_s=10.0,
                       heartbeat_s=0.05) == "skipped"  # a message delivered twice
