"""Repositories: exact round trips of fleets and profiles, and the run state machine
(claim once, heartbeat only by the owner, reaper, idempotent result writes, cancel)."""

from __future__ import annotations

from datetime import timedelta

import numpy as np
import pytest

from dpflex.core.errors import ConflictError
from dpflex.core.fleet import FLEET_NUMERIC_COLUMNS
from dpflex.core.run_lifecycle import IllegalMoveError
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import profiles as profile_repo
from dpflex.storage import runs as run_repo
from dpflex.storage.accounts import local_organisation_id as local_org
from dpflex.storage.clock import utcnow
from dpflex.storage.models import RunRow
from service_support import small_fleet, small_profile


def _inputs(db, n=4):
    now = utcnow()
    with db.write() as session:
        fleet = fleet_repo.create_fleet(
            session=session, organisation_id=local_org(session=session),
            name="f", fleet=small_fleet(n), sha256="0" * 64, now=now)
        profile = profile_repo.create_profile(
            session=session, organisation_id=local_org(session=session),
            name="p", profile=small_profile(), sha256="1" * 64, now=now)
    return fleet, profile


def _run(db, fleet, profile):
    with db.write() as session:
        return run_repo.create_run(
            session=session, fleet=fleet, profile=profile,
            privacy={"epsilon": 1.0, "sensitivity_kw": 1.0}, control={"controller": "greedy"},
            accounting={}, steps=profile.steps, now=utcnow()).id


def _result(steps=24, n=4) -> run_repo.ResultData:
    return run_repo.ResultData(steps=steps, n_buildings=n, timeseries={"step": list(range(steps))},
                               solver={}, building_ids=b"x", hvac_on=b"y", temp_indoor_c=b"z",
                               manifest_json="{}", metrics={"steps": steps})


def test_fleets_and_profiles_round_trip_exactly(db):
    fleet_row, profile_row = _inputs(db, 5)
    with db.read() as session:
        fleet = fleet_repo.load_fleet(session=session, fleet_id=fleet_row.id)
        profile = profile_repo.load_profile(session=session, profile_id=profile_row.id)
    original = small_fleet(5)
    assert fleet.building_id == original.building_id
    for col in FLEET_NUMERIC_COLUMNS:
        np.testing.assert_array_equal(getattr(fleet, col), getattr(original, col))
    expected = small_profile()
    assert profile.timestamp == expected.timestamp
    assert [t.utcoffset() for t in profile.timestamp] == [t.utcoffset()
                                                          for t in expected.timestamp]
    for col in ("pv_kw", "temp_outdoor_c", "ghi_w_m2"):
        np.testing.assert_array_equal(getattr(profile, col), getattr(expected, col))
    assert profile.t_step_h == expected.t_step_h


def test_a_run_is_claimed_once_and_only_its_owner_heartbeats(db):
    run_id = _run(db, *_inputs(db))
    now = utcnow()
    with db.write() as s:
        assert run_repo.claim_run(session=s, run_id=run_id, owner="a", now=now, lease_s=30)
    with db.write() as s:
        assert not run_repo.claim_run(session=s, run_id=run_id, owner="b", now=now, lease_s=30)
        assert run_repo.heartbeat(session=s, run_id=run_id, owner="a", step=3, now=now,
                                  lease_s=30)
        assert not run_repo.heartbeat(session=s, run_id=run_id, owner="b", step=4, now=now,
                                      lease_s=30)
    with db.read() as s:
        run = run_repo.get_run(session=s, run_id=run_id)
        assert (run.status, run.attempts, run.progress_step, run.lease_owner) == (
            "running", 1, 3, "a")


def test_the_reaper_requeues_expired_leases_then_fails_after_max_attempts(db):
    run_id = _run(db, *_inputs(db))
    t0 = utcnow()
    for attempt in (1, 2):
        with db.write() as s:
            assert run_repo.claim_run(session=s, run_id=run_id, owner=f"w{attempt}", now=t0,
                                      lease_s=5)
        with db.write() as s:  # lease still valid: nothing to reap
            assert run_repo.reap_stale_runs(session=s, now=t0 + timedelta(seconds=4),
                                            max_attempts=2).requeued == []
        with db.write() as s:
            report = run_repo.reap_stale_runs(session=s, now=t0 + timedelta(seconds=6),
                                              max_attempts=2)
        if attempt == 1:
            assert report.requeued == [run_id] and report.failed == []
        else:
            assert report.failed == [run_id]
    with db.read() as s:
        run = run_repo.get_run(session=s, run_id=run_id)
    assert run.status == "failed" and run.error["error"] == "WorkerLostError"
    assert run.attempts == 2


def test_the_reaper_requeues_a_run_whose_owner_is_dead_before_its_lease_expires(db):
    run_id = _run(db, *_inputs(db))
    now = utcnow()
    with db.write() as s:
        run_repo.claim_run(session=s, run_id=run_id, owner="dead", now=now, lease_s=600)
    with db.write() as s:
        report = run_repo.reap_stale_runs(session=s, now=now, max_attempts=3,
                                          owner_is_dead=lambda owner: owner == "dead")
    assert report.requeued == [run_id]


def test_a_retried_result_write_replaces_never_duplicates(db):
    run_id = _run(db, *_inputs(db))
    now = utcnow()
    with db.write() as s:
        run_repo.claim_run(session=s, run_id=run_id, owner="a", now=now, lease_s=30)
    with db.write() as s:
        assert run_repo.store_result(session=s, run_id=run_id, owner="a", data=_result(),
                                     now=now)
    with db.write() as s:  # a stale owner cannot write, even a second time
        assert not run_repo.store_result(session=s, run_id=run_id, owner="a", data=_result(),
                                         now=now)
    # simulate a result row left over by an earlier attempt, then a new attempt succeeding
    with db.write() as s:
        s.get(RunRow, run_id).status = "queued"
    with db.write() as s:
        run_repo.claim_run(session=s, run_id=run_id, owner="b", now=now, lease_s=30)
    with db.write() as s:
        assert run_repo.store_result(session=s, run_id=run_id, owner="b", data=_result(),
                                     now=now)
    with db.read() as s:
        assert run_repo.count_results(session=s, run_id=run_id) == 1
        assert run_repo.get_run(session=s, run_id=run_id).status == "succeeded"


def test_cancel_transitions(db):
    fleet, profile = _inputs(db)
    queued, running = _run(db, fleet, profile), _run(db, fleet, profile)
    now = utcnow()
    with db.write() as s:
        run_repo.claim_run(session=s, run_id=running, owner="a", now=now, lease_s=30)
    with db.write() as s:
        assert run_repo.request_cancel(session=s, run_id=queued, now=now) == "cancelled"
        assert run_repo.request_cancel(session=s, run_id=running, now=now) == "running"
        assert run_repo.cancel_requested(session=s, run_id=running)
        assert not run_repo.claim_run(session=s, run_id=queued, owner="b", now=now, lease_s=1)
        assert run_repo.finish_run(session=s, run_id=running, owner="a", status="cancelled",
                                   now=now)
        assert run_repo.request_cancel(session=s, run_id=running, now=now) == "cancelled"
    done = _run(db, fleet, profile)
    with db.write() as s:
        run_repo.claim_run(session=s, run_id=done, owner="a", now=now, lease_s=30)
        run_repo.store_result(session=s, run_id=done, owner="a", data=_result(), now=now)
    with pytest.raises(ConflictError, match="succeeded"), db.write() as s:
        run_repo.request_cancel(session=s, run_id=done, now=now)


def test_release_gives_the_run_back_without_counting_the_attempt(db):
    run_id = _run(db, *_inputs(db))
    now = utcnow()
    with db.write() as s:
        run_repo.claim_run(session=s, run_id=run_id, owner="a", now=now, lease_s=30)
    with db.write() as s:
        assert run_repo.release_run(session=s, run_id=run_id, owner="a", now=now)
    with db.read() as s:
        run = run_repo.get_run(session=s, run_id=run_id)
        assert (run.status, run.attempts, run.lease_owner) == ("queued", 0, None)
        assert run_repo.queued_run_ids(session=s) == [run_id]
        assert run_repo.queued_run_ids(session=s, enqueued_before=now - timedelta(1)) == []


def test_the_reaper_cancels_a_run_whose_cancel_was_requested_when_its_worker_stops(db):
    run_id = _run(db, *_inputs(db))
    t0 = utcnow()
    with db.write() as s:
        run_repo.claim_run(session=s, run_id=run_id, owner="w", now=t0, lease_s=5)
        assert run_repo.request_cancel(session=s, run_id=run_id, now=t0) == "running"
    with db.write() as s:  # the worker froze: its lease expires with the flag set
        report = run_repo.reap_stale_runs(session=s, now=t0 + timedelta(seconds=6),
                                          max_attempts=1)
    assert (report.cancelled, report.requeued, report.failed) == ([run_id], [], [])
    with db.read() as s:
        run = run_repo.get_run(session=s, run_id=run_id)
    assert (run.status, run.lease_owner, run.error) == ("cancelled", None, None)
    assert run.finished_at is not None


def test_a_queued_run_with_its_cancel_flag_is_cancelled_not_left_queued(db):
    run_id = _run(db, *_inputs(db))
    with db.write() as s:  # as an earlier reaper left it: re-queued with the flag set
        row = s.get(RunRow, run_id)
        row.cancel_requested = True
    with db.write() as s:
        report = run_repo.reap_stale_runs(session=s, now=utcnow(), max_attempts=3)
    assert report.cancelled == [run_id]
    with db.read() as s:
        assert run_repo.get_run(session=s, run_id=run_id).status == "cancelled"


def test_releasing_a_run_whose_cancel_was_requested_cancels_it(db):
    run_id = _run(db, *_inputs(db))
    now = utcnow()
    with db.write() as s:
        run_repo.claim_run(session=s, run_id=run_id, owner="w", now=now, lease_s=30)
        run_repo.request_cancel(session=s, run_id=run_id, now=now)
    with db.write() as s:
        assert run_repo.release_run(session=s, run_id=run_id, owner="w", now=now)
    with db.read() as s:
        run = run_repo.get_run(session=s, run_id=run_id)
    assert (run.status, run.attempts) == ("cancelled", 0)


def test_the_optional_compressor_columns_round_trip_with_null_for_not_given(db):
    from dataclasses import replace

    base = small_fleet(3)
    fleet = replace(base, min_on_minutes=np.array([20.0, np.nan, 0.0]),
                    min_off_minutes=np.array([np.nan, 7.5, 0.0]),
                    hvac_on_initial=np.array([1.0, 0.0, np.nan]),
                    spell_initial_minutes=np.array([3.0, np.nan, np.nan]))
    with db.write() as session:
        row = fleet_repo.create_fleet(session=session, organisation_id=local_org(session=session),
                                      name="c", fleet=fleet, sha256="1" * 64, now=utcnow())
        fleet_id = row.id
    with db.read() as session:
        back = fleet_repo.load_fleet(session=session, fleet_id=fleet_id)
        stored = fleet_repo.list_buildings(session=session, fleet_id=fleet_id, limit=5,
                                           offset=0)
    for col in ("min_on_minutes", "min_off_minutes", "hvac_on_initial",
                "spell_initial_minutes"):
        np.testing.assert_array_equal(getattr(back, col), getattr(fleet, col), err_msg=col)
    assert stored[1].min_on_minutes is None and stored[0].min_on_minutes == 20.0


def test_storage_refuses_a_status_update_the_lifecycle_does_not_list(db):
    fleet, profile = _inputs(db)
    run_id = _run(db, fleet, profile)
    now = utcnow()
    with db.write() as s:
        assert run_repo.claim_run(session=s, run_id=run_id, owner="a", now=now, lease_s=30)
    with pytest.raises(IllegalMoveError, match="from 'running' to 'running'"), \
            db.write() as s:
        run_repo.finish_run(session=s, run_id=run_id, owner="a", status="running", now=now)
    with db.read() as s:
        row = s.get(RunRow, run_id)
        assert row.status == "running" and row.finished_at is None
