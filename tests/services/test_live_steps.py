"""Deciding live steps (docs/live.md, Deciding step k): a step decides only from what was
recorded by its cut-off; two workers racing on a step decide it once with one command
batch; a worker whose lease expired cannot commit; a worker taking a session over
rebuilds the stepper by replay and decides as the one before it would have; the budget
running out stops releasing and commanding; shadow mode sends nothing; a silent meter
releases and spends nothing for its step; a step whose end passed is missed; stale units
get no command and offline units are excluded and alarmed. On SQLite and PostgreSQL; the
session clock is simulated and every wall instant is handed in (nothing sleeps)."""

from __future__ import annotations

import threading
from datetime import timedelta

import numpy as np
import pytest
from sqlalchemy import select

from dpflex.services import live_sessions as live
from dpflex.services import live_steps as steps
from dpflex.services.live_sessions import BuildingReading, MeterReading
from dpflex.storage import live_sessions as repo
from dpflex.storage.models import (
    LiveAlarmRow,
    LiveSessionRow,
    LiveStepRow,
    PrivacySpendRow,
)
from live_backend_support import (
    SPEED,
    WALL0,
    count,
    create,
    decide_at,
    feed,
    make_org,
    request,
    t,
    wall_at,
)
from service_fixtures import backend, db, settings  # noqa: F401  (fixtures)


def step_row(database, sid: int, k: int) -> LiveStepRow:
    with database.read() as session:
        row = repo.get_step(session=session, session_id=sid, k=k)
    assert row is not None
    return row


def spends(database, sid: int) -> int:
    return count(database, PrivacySpendRow, live_session_id=sid)


def commands(database, sid: int, k: int | None = None) -> int:
    with database.read() as session:
        return repo.count_commands(session=session, session_id=sid, k=k)


def session_status(database, sid: int) -> str:
    with database.read() as session:
        row = session.get(LiveSessionRow, sid)
        assert row is not None
        return row.status


def test_a_session_decides_each_step_releases_the_one_before_and_commands(db):  # noqa: F811
    org = make_org(db)
    sid = create(db, org).id
    worker = steps.LiveStepWorker(db, "w1")
    n = len(org.building_ids)
    for k in range(3):
        feed(db, org, sid, k)
        assert worker.decide_due(decide_at(k)) == [(sid, k)]
        assert worker.decide_due(decide_at(k, 40.0)) == []  # decided once
    row = step_row(db, sid, 2)
    assert row.status == "decided" and row.units_fresh == n and row.attempts == 1
    noise = live_noise(db, sid)
    assert row.released_pv_kw == 42.0  # the meter's row of step 1, fed at t_2
    assert row.released_reference_kw == pytest.approx(42.0 - noise[1])
    assert commands(db, sid) == 3 * n and spends(db, sid) == 2  # steps 0 and 1 released
    with db.read() as session:
        cmds = repo.commands_since(session=session, session_id=sid, since=0, limit=100)
    assert [c.seq for c in cmds] == sorted(c.seq for c in cmds)
    assert {c.valid_from for c in cmds if c.k == 2} == {t(2)}


def live_noise(database, sid: int) -> np.ndarray:
    with database.read() as session:
        row = session.get(LiveSessionRow, sid)
        assert row is not None
        return repo.noise_kw(row)


def _decision(database, sid: int, k: int) -> tuple:
    row = step_row(database, sid, k)
    n = row.units_fresh + row.units_stale + row.units_offline
    return (repo.step_hvac_on(row, n).tolist(),
            repo.step_floats(row.temp_estimated_c, (n,)).tolist(),
            row.released_reference_kw, row.units_fresh, row.reference_planned_kw)


def test_a_step_decides_only_from_what_was_recorded_by_its_cutoff(db):  # noqa: F811
    org = make_org(db)
    a, b, c = (create(db, org).id for _ in range(3))  # the same seed: the same noise
    b0 = org.building_ids[0]
    for sid in (a, b, c):
        feed(db, org, sid, 0)
        feed(db, org, sid, 1, meter=False, buildings=org.building_ids[1:])
    # b: the meter's row of step 0 and b0's reading at t_1 arrive after c_1 (late);
    # c: the same readings, in time
    late = live.ingest_telemetry(db, org.org_id, b, [MeterReading(t(0), 40.0, 30.0, 700.0)],
                                 [BuildingReading(b0, t(1), 26.0, 0)],
                                 wall=wall_at(t(1) + timedelta(seconds=35)))
    assert late.late == 2
    live.ingest_telemetry(db, org.org_id, c, [MeterReading(t(0), 40.0, 30.0, 700.0)],
                          [BuildingReading(b0, t(1), 26.0, 0)],
                          wall=wall_at(t(1) + timedelta(seconds=20)))
    worker = steps.LiveStepWorker(db, "w1")
    worker.decide_due(decide_at(0))
    assert set(worker.decide_due(decide_at(1, 40.0))) == {(a, 1), (b, 1), (c, 1)}
    assert _decision(db, b, 1) == _decision(db, a, 1)  # the late readings changed nothing
    assert step_row(db, b, 1).released_reference_kw is None and spends(db, b) == 0
    assert _decision(db, c, 1) != _decision(db, a, 1)  # in time, they are used
    assert step_row(db, c, 1).released_reference_kw is not None and spends(db, c) == 1


def test_two_workers_racing_on_one_step_decide_it_once(db):  # noqa: F811
    org = make_org(db)
    sid = create(db, org).id
    n = len(org.building_ids)
    workers = [steps.LiveStepWorker(db, f"racer-{i}") for i in range(2)]
    for k in range(4):
        feed(db, org, sid, k)
        gate = threading.Barrier(2)
        results: list[list[tuple[int, int]]] = [[], []]

        def race(i: int, k: int = k, gate: threading.Barrier = gate,
                 results: list = results) -> None:
            gate.wait()
            results[i] = workers[i].decide_due(decide_at(k))

        threads = [threading.Thread(target=race, args=(i,)) for i in range(2)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        assert sorted(results[0] + results[1]) == [(sid, k)]
        assert commands(db, sid, k) == n and step_row(db, sid, k).attempts == 1
    assert count(db, LiveStepRow, session_id=sid) == 4 and spends(db, sid) == 3


def test_a_worker_whose_lease_expired_cannot_commit(db):  # noqa: F811
    org = make_org(db)
    sid = create(db, org).id
    n = len(org.building_ids)
    feed(db, org, sid, 0)
    lease_s = 5.0
    now = decide_at(0)
    cutoff = t(0) + timedelta(seconds=30)
    # A claims and decides, then stalls past its lease; B takes over and commits
    assert steps.claim_step(db, sid, 0, "A", now=now, lease_s=lease_s, cutoff_at=cutoff)
    prep = steps.prepare_step(db, sid, 0, "A", wall_clock=lambda: now)
    assert prep is not None and len(prep.commands) == n
    b = steps.LiveStepWorker(db, "B", lease_s=lease_s)
    assert b.decide_due(now + timedelta(seconds=lease_s - 1)) == []  # A's lease still runs
    assert b.decide_due(now + timedelta(seconds=lease_s + 1)) == [(sid, 0)]
    with pytest.raises(steps.LeaseLostError):
        steps.commit_step(db, prep, "A", now=now + timedelta(seconds=1))
    assert commands(db, sid, 0) == n  # B's batch only
    row = step_row(db, sid, 0)
    assert row.attempts == 2 and row.worker_id == "B"
    # step 1: A claims, nobody takes over, but A commits after its lease ended: refused
    feed(db, org, sid, 1)
    now1 = decide_at(1)
    assert steps.claim_step(db, sid, 1, "A", now=now1, lease_s=lease_s,
                            cutoff_at=t(1) + timedelta(seconds=30))
    prep1 = steps.prepare_step(db, sid, 1, "A", wall_clock=lambda: now1)
    assert prep1 is not None
    with pytest.raises(steps.LeaseLostError):
        steps.commit_step(db, prep1, "A", now=now1 + timedelta(seconds=lease_s + 0.5))
    assert commands(db, sid, 1) == 0 and spends(db, sid) == 0
    assert step_row(db, sid, 1).status == "deciding"
    assert b.decide_due(now1 + timedelta(seconds=lease_s + 1)) == [(sid, 1)]
    assert commands(db, sid, 1) == n and spends(db, sid) == 1
    # step 2: B takes the step over from A and is still deciding when A commits
    feed(db, org, sid, 2)
    now2 = decide_at(2)
    cut2 = t(2) + timedelta(seconds=30)
    assert steps.claim_step(db, sid, 2, "A", now=now2, lease_s=lease_s, cutoff_at=cut2)
    prep_a = steps.prepare_step(db, sid, 2, "A", wall_clock=lambda: now2)
    later = now2 + timedelta(seconds=lease_s + 1)
    assert steps.claim_step(db, sid, 2, "B", now=later, lease_s=lease_s, cutoff_at=cut2)
    prep_b = steps.prepare_step(db, sid, 2, "B", wall_clock=lambda: later)
    assert prep_a is not None and prep_b is not None
    with pytest.raises(steps.LeaseLostError):  # at an instant its old lease covered: B's now
        steps.commit_step(db, prep_a, "A", now=now2 + timedelta(seconds=1))
    assert commands(db, sid, 2) == 0
    assert steps.commit_step(db, prep_b, "B", now=later) == "decided"
    assert commands(db, sid, 2) == n and step_row(db, sid, 2).attempts == 2


def test_a_rebuilt_stepper_decides_as_the_one_in_memory(db):  # noqa: F811
    org = make_org(db, n=5)
    sid = create(db, org, control={"controller": "miqp", "forecast": "persistence",
                                   "horizon_steps": 4}).id
    worker = steps.LiveStepWorker(db, "w1")
    for k in range(3):
        feed(db, org, sid, k, temp_c=23.5 + (k % 2))
        assert worker.decide_due(decide_at(k)) == [(sid, k)]
    feed(db, org, sid, 3, temp_c=24.0, buildings=org.building_ids[1:])  # one unit stale
    held = worker.steppers[sid]
    in_memory = steps.prepare_step(db, sid, 3, "w1", stepper=held)
    rebuilt = steps.prepare_step(db, sid, 3, "w2", stepper=None)
    assert in_memory is not None and rebuilt is not None
    assert in_memory.outcome is not None and rebuilt.outcome is not None
    assert rebuilt.outcome.hvac_on.tolist() == in_memory.outcome.hvac_on.tolist()
    np.testing.assert_array_equal(rebuilt.outcome.plan, in_memory.outcome.plan)
    np.testing.assert_array_equal(rebuilt.outcome.reference_seen_kw,
                                  in_memory.outcome.reference_seen_kw)
    np.testing.assert_array_equal(rebuilt.outcome.margin_c, in_memory.outcome.margin_c)


def test_budget_exhaustion_stops_releasing_and_commanding(db):  # noqa: F811
    # b = 1.661 kW on Delta Q 1 kW: one step spends 0.60; a budget of 1.0 holds one
    org = make_org(db, budget=1.0)
    sid = create(db, org).id
    worker = steps.LiveStepWorker(db, "w1")
    n = len(org.building_ids)
    for k in range(2):
        feed(db, org, sid, k)
        assert worker.decide_due(decide_at(k)) == [(sid, k)]
    assert spends(db, sid) == 1
    feed(db, org, sid, 2)
    assert worker.decide_due(decide_at(2)) == []  # releasing step 1 would exceed it
    assert session_status(db, sid) == "budget_exhausted"
    assert step_row(db, sid, 2).status == "failed"
    assert spends(db, sid) == 1 and commands(db, sid) == 2 * n
    assert count(db, LiveAlarmRow, session_id=sid, kind="budget_exhausted") == 1
    feed_refused = pytest.raises(Exception)
    with feed_refused:  # an exhausted session takes no more telemetry
        feed(db, org, sid, 3)
    assert worker.decide_due(decide_at(3)) == []
    assert count(db, LiveStepRow, session_id=sid) == 3 and commands(db, sid) == 2 * n


def test_shadow_mode_decides_and_releases_but_writes_no_commands(db):  # noqa: F811
    org = make_org(db)
    sid = create(db, org, mode="shadow").id
    worker = steps.LiveStepWorker(db, "w1")
    for k in range(3):
        feed(db, org, sid, k)
        assert worker.decide_due(decide_at(k)) == [(sid, k)]
    assert commands(db, sid) == 0 and spends(db, sid) == 2
    assert step_row(db, sid, 2).hvac_on is not None  # decided and recorded all the same
    live.update_session(db, org.org_id, org.user_id, sid, mode="dispatch",
                        wall=decide_at(3))
    feed(db, org, sid, 3)
    assert worker.decide_due(decide_at(3)) == [(sid, 3)]
    assert commands(db, sid) == len(org.building_ids)


def test_a_silent_meter_releases_and_spends_nothing_for_its_step(db):  # noqa: F811
    org = make_org(db)
    sid = create(db, org).id
    worker = steps.LiveStepWorker(db, "w1")
    for k in range(4):
        feed(db, org, sid, k, meter=k != 2)  # step 1's row never comes
        assert worker.decide_due(decide_at(k)) == [(sid, k)]
    silent = step_row(db, sid, 2)
    assert silent.meter_silent and silent.released_reference_kw is None
    assert step_row(db, sid, 3).released_reference_kw is not None
    with db.read() as session:
        instants = sorted(r.instant_utc.replace(tzinfo=None) for r in session.scalars(
            select(PrivacySpendRow).where(PrivacySpendRow.live_session_id == sid)))
    assert instants == [t(0).replace(tzinfo=None), t(2).replace(tzinfo=None)]
    assert count(db, LiveAlarmRow, session_id=sid, kind="meter_silent") == 1
    assert commands(db, sid, 2) == len(org.building_ids)  # the fleet follows the forecast


def test_a_step_whose_end_passed_undecided_is_missed(db):  # noqa: F811
    org = make_org(db)
    sid = create(db, org).id
    worker = steps.LiveStepWorker(db, "w1")
    feed(db, org, sid, 0)
    assert worker.decide_due(decide_at(0)) == [(sid, 0)]
    feed(db, org, sid, 2)
    assert worker.decide_due(decide_at(2)) == [(sid, 2)]  # step 1 ended undecided
    assert step_row(db, sid, 1).status == "missed" and commands(db, sid, 1) == 0
    assert count(db, LiveAlarmRow, session_id=sid, kind="step_missed") == 1


def test_stale_units_get_no_command_and_offline_units_are_excluded_and_alarmed(db):  # noqa: F811
    # fresh: a reading at most 1 step old; stale: at most 2; offline beyond
    org = make_org(db, n=4)
    sid = create(db, org, stale_after_steps=1, offline_after_steps=2).id
    b0, b1, *rest = org.building_ids
    worker = steps.LiveStepWorker(db, "w1")
    feed(db, org, sid, 0)
    assert worker.decide_due(decide_at(0)) == [(sid, 0)]
    feed(db, org, sid, 1, buildings=[b1, *rest])
    assert worker.decide_due(decide_at(1)) == [(sid, 1)]
    assert step_row(db, sid, 1).units_fresh == 4  # b0's reading one step old: fresh
    feed(db, org, sid, 2, buildings=rest)  # b0 two steps old, b1 one
    worker.decide_due(decide_at(2))
    row = step_row(db, sid, 2)
    assert (row.units_fresh, row.units_stale, row.units_offline) == (3, 1, 0)
    with db.read() as session:
        cmd_ids = {c.building_id for c in repo.commands_since(
            session=session, session_id=sid, since=0, limit=100) if c.k == 2}
    assert cmd_ids == {b1, *rest}  # the stale unit is left to its thermostat
    feed(db, org, sid, 3, buildings=rest)  # b0 three steps old: offline; b1 stale
    worker.decide_due(decide_at(3))
    row = step_row(db, sid, 3)
    assert (row.units_fresh, row.units_stale, row.units_offline) == (2, 1, 1)
    assert repo.step_hvac_on(row, 4)[0] == 0  # excluded: no power
    with db.read() as session:
        alarms = list(session.scalars(select(LiveAlarmRow).where(
            LiveAlarmRow.session_id == sid, LiveAlarmRow.kind == "unit_offline")))
    assert [(a.k, a.building_id) for a in alarms] == [(3, b0)]


def test_commands_steps_status_and_the_public_link_read_what_was_decided(db):  # noqa: F811
    org = make_org(db)
    view = create(db, org, seed=None)
    sid = view.id
    assert view.public_token is not None
    token = view.public_token
    worker = steps.LiveStepWorker(db, "w1")
    n = len(org.building_ids)
    for k in range(3):
        feed(db, org, sid, k)
        worker.decide_due(decide_at(k))
    first, next_since = live.commands_since(db, org.org_id, sid, 0, n + 1)
    assert len(first) == n + 1 and next_since == first[-1].seq
    rest, last = live.commands_since(db, org.org_id, sid, next_since, 1000)
    assert len(rest) == 2 * n - 1 and live.commands_since(db, org.org_id, sid, last, 10) == (
        [], last)
    assert len({c.command_id for c in first + rest}) == 3 * n  # one id per (k, unit)
    assert first[0].as_dict()["valid_from"] == t(0).isoformat()
    views = live.session_steps(db, org.org_id, sid)
    assert [v.k for v in views] == [0, 1, 2] and views[2].reference_kw is None
    assert views[0].reference_kw == step_row(db, sid, 1).released_reference_kw
    assert views[0].tracking_error_kw == pytest.approx(
        views[0].fleet_power_kw - views[0].reference_kw)
    status = live.session_status(db, org.org_id, sid, wall=decide_at(2, 45.0))
    assert status.next_step == 3 and status.next_cutoff == t(3) + timedelta(seconds=30)
    assert status.units_fresh == n and status.meter_silent is False
    assert 0 < status.epsilon_left_24h < 1000.0  # two releases spent on the source
    public = live.public_live_release(db, token)
    assert public.timestamps == [t(0), t(1)]
    assert public.reference_kw == [views[0].reference_kw, views[1].reference_kw]
    assert "pv_kw" not in public.as_dict() and "noise_kw" not in public.as_dict()
    with pytest.raises(live.NotFoundError):
        live.public_live_release(db, "not-a-token")


def test_public_instants_are_released_as_zero_and_spend_nothing(db):  # noqa: F811
    # Golden CO: 08:00 UTC is 02:00 local, the sun far below the horizon
    org = make_org(db, location=(39.74, -105.18))
    night = t(0).replace(hour=8)
    view = live.create_session(db, org.org_id, org.user_id,
                               request(org, start_at=night, steps=3), wall=WALL0)
    assert view.steps_per_day_private < 144  # the daily target spread over fewer steps
    noise = live_noise(db, view.id)
    assert noise.tolist() == [0.0, 0.0, 0.0]
    worker = steps.LiveStepWorker(db, "w1")
    for k in range(2):
        at = night + timedelta(minutes=10 * k)
        live.ingest_telemetry(
            db, org.org_id, view.id,
            [MeterReading(at - timedelta(minutes=10), 0.0, 18.0, 0.0)] if k else [],
            [BuildingReading(b, at, 23.0, 1) for b in org.building_ids],
            wall=WALL0 + (at - night + timedelta(seconds=1)) / SPEED)
        assert worker.decide_due(WALL0 + (at - night + timedelta(seconds=31)) / SPEED) == [
            (view.id, k)]
    assert step_row(db, view.id, 1).released_reference_kw == 0.0
    assert spends(db, view.id) == 0


def test_a_step_that_cannot_be_decided_is_recorded_failed_and_the_next_goes_on(
        db, monkeypatch):  # noqa: F811
    org = make_org(db)
    sid = create(db, org).id
    worker = steps.LiveStepWorker(db, "w1")
    feed(db, org, sid, 0)
    real = steps.LoopStepper.decide

    def broken(self, *args, **kwargs):
        raise RuntimeError("the solver broke")

    monkeypatch.setattr(steps.LoopStepper, "decide", broken)
    assert worker.decide_due(decide_at(0)) == []
    row = step_row(db, sid, 0)
    assert row.status == "failed" and "the solver broke" in row.error["reason"]
    assert commands(db, sid) == 0 and spends(db, sid) == 0
    assert count(db, LiveAlarmRow, session_id=sid, kind="step_failed") == 1
    monkeypatch.setattr(steps.LoopStepper, "decide", real)
    feed(db, org, sid, 1)
    assert worker.decide_due(decide_at(1)) == [(sid, 1)]  # rebuilt over the failed step
    assert session_status(db, sid) == "running"


def test_a_session_whose_fleet_was_deleted_fails_at_its_next_step(db):  # noqa: F811
    from dpflex.storage import fleets as fleet_repo

    org = make_org(db)
    sid = create(db, org).id
    feed(db, org, sid, 0)
    with db.write() as session:
        fleet_repo.delete_fleet(session=session, fleet_id=org.fleet_id)
    worker = steps.LiveStepWorker(db, "w1")
    assert worker.decide_due(decide_at(0)) == []
    assert session_status(db, sid) == "failed" and step_row(db, sid, 0).status == "failed"
    assert worker.decide_due(decide_at(1)) == [] and commands(db, sid) == 0


def test_a_step_past_its_deadline_records_the_path_that_decided_it_and_alarms(db):  # noqa: F811
    org = make_org(db)
    sid = create(db, org, control={"controller": "miqp", "forecast": "persistence",
                                   "horizon_steps": 3}, deadline_s=0.0).id
    worker = steps.LiveStepWorker(db, "w1")
    feed(db, org, sid, 0)
    assert worker.decide_due(decide_at(0)) == [(sid, 0)]
    row = step_row(db, sid, 0)
    # a 0 s deadline leaves the step to the fallback chain (docs/solver.md)
    assert row.decided_by in ("previous_plan", "greedy") and row.deadline_met is False
    assert row.stats["deadline"]["decided_by"] == row.decided_by
    assert count(db, LiveAlarmRow, session_id=sid, kind="deadline_missed") == 1
    assert commands(db, sid, 0) == len(org.building_ids)  # decided all the same


def test_a_wall_clock_session_runs_from_its_start_and_stops_after_its_last_step(db):  # noqa: F811
    org = make_org(db)
    start = WALL0.replace(minute=10, second=0)  # the next boundary after WALL0
    view = live.create_session(db, org.org_id, org.user_id,
                               request(org, start_at=None, speed=None, steps=2), wall=WALL0)
    assert view.start_at == start and view.status == "scheduled"
    worker = steps.LiveStepWorker(db, "w1")
    assert worker.decide_due(WALL0 + timedelta(seconds=30)) == []
    assert session_status(db, view.id) == "scheduled"
    for k in range(2):
        at = start + timedelta(minutes=10 * k)
        live.ingest_telemetry(db, org.org_id, view.id,
                              [MeterReading(at - timedelta(minutes=10), 3.0, 25.0, 500.0)]
                              if k else [],
                              [BuildingReading(b, at, 23.0, 1) for b in org.building_ids],
                              wall=at + timedelta(seconds=2))
        assert worker.decide_due(at + timedelta(seconds=31)) == [(view.id, k)]
        assert session_status(db, view.id) == ("running" if k == 0 else "stopped")
    assert live.get_session(db, org.org_id, view.id).status == "stopped"


def test_the_budget_is_checked_again_in_the_commit(db):  # noqa: F811
    # two sessions of one source, a budget for one step's spend: both prepare step 1
    # while it fits; the first to commit spends it, the second finds it exhausted
    org = make_org(db, budget=1.0)
    a, b = create(db, org).id, create(db, org).id
    worker = steps.LiveStepWorker(db, "w1")
    for sid in (a, b):
        feed(db, org, sid, 0)
    assert sorted(worker.decide_due(decide_at(0))) == [(a, 0), (b, 0)]
    now = decide_at(1)
    preps = {}
    for sid in (a, b):
        feed(db, org, sid, 1)
        assert steps.claim_step(db, sid, 1, "w2", now=now, lease_s=30.0,
                                cutoff_at=t(1) + timedelta(seconds=30))
        preps[sid] = steps.prepare_step(db, sid, 1, "w2", wall_clock=lambda: now)
        assert preps[sid] is not None and not preps[sid].budget_refused
    assert steps.commit_step(db, preps[a], "w2", now=now) == "decided"
    assert steps.commit_step(db, preps[b], "w2", now=now) == "budget_exhausted"
    assert spends(db, a) == 1 and spends(db, b) == 0 and commands(db, b, 1) == 0
    assert session_status(db, b) == "budget_exhausted" and session_status(db, a) == "running"


def test_a_claim_lasts_the_steps_deadline_on_top_of_the_lease(db):  # noqa: F811
    """A solve that keeps its deadline is never taken over while it runs: a worker's claim
    covers ``lease_s`` plus the session's ``deadline_s``."""
    org = make_org(db)
    lease_s, deadline_s = 2.0, 4.0
    sid = create(db, org, deadline_s=deadline_s).id
    feed(db, org, sid, 0)

    class Stalled(steps.LiveStepWorker):
        def decide_claimed(self, sid: int, k: int, now=None) -> str:
            return "lease_lost"  # claimed, then still solving

    now = decide_at(0)
    assert Stalled(db, "A", lease_s=lease_s).decide_due(now) == []
    assert step_row(db, sid, 0).status == "deciding"
    b = steps.LiveStepWorker(db, "B", lease_s=lease_s)
    assert b.decide_due(now + timedelta(seconds=lease_s + 1)) == []  # A's deadline runs
    assert b.decide_due(now + timedelta(seconds=lease_s + deadline_s + 0.5)) == [(sid, 0)]
    assert step_row(db, sid, 0).attempts == 2


def test_a_session_takes_the_organisations_compressor_defaults(db):  # noqa: F811
    """The run path's precedence (docs/model.md, Compressor protection): a fleet row and a
    control that give no minimum take the organisation's."""
    from dpflex.services.audit import Actor
    from dpflex.services.compressor_defaults import set_defaults

    org = make_org(db)
    set_defaults(db, org.org_id, actor=Actor(organisation_id=org.org_id, user_id=org.user_id,
                                             name="admin"),
                 min_on_minutes=20.0, min_off_minutes=30.0, max_starts_per_hour=2.0)
    sid = create(db, org).id
    with db.read() as session:
        ctx = steps.load_context(session, sid)
    assert ctx is not None
    limits = steps.new_stepper(ctx).limits
    assert np.all(limits.min_on_minutes == 20.0) and np.all(limits.min_off_minutes == 30.0)
    assert np.all(limits.max_starts_per_hour == 2.0)


@pytest.mark.parametrize("controller", ["greedy", "miqp"])
def test_a_sessions_decisions_keep_every_minimum_on_and_off_time(db, controller):  # noqa: F811
    """Compressor protection is a hard limit of live steps too
    (docs/model.md, Compressor protection): a reference swinging from nothing to
    everything every step, with 30-minute minimums at 10-minute steps: no spell after a
    unit's first is shorter than 3 steps; without them the same session switches every
    step."""
    from dpflex.core.compressor import spell_lengths_steps
    from dpflex.services.audit import Actor
    from dpflex.services.compressor_defaults import set_defaults
    from dpflex.storage import fleets as fleet_repo

    def spells(minimum: float | None) -> list[tuple[int, int, bool, bool, bool]]:
        org = make_org(db, email=f"op{minimum}@live.example")
        set_defaults(db, org.org_id, actor=Actor(organisation_id=org.org_id,
                                                 user_id=org.user_id, name="admin"),
                     min_on_minutes=minimum, min_off_minutes=minimum)
        sid = create(db, org, control={"controller": controller, "forecast": "persistence",
                                       "horizon_steps": 3}).id
        with db.read() as session:
            fleet = fleet_repo.load_fleet(session=session, fleet_id=org.fleet_id)
        worker = steps.LiveStepWorker(db, "w1")
        for k in range(12):
            pv_kw = 0.0 if k % 2 else 10.0 * float(fleet.hvac_power_kw.sum())
            live.ingest_telemetry(
                db, org.org_id, sid, [MeterReading(t(k - 1), pv_kw, 30.0, 700.0)] if k else [],
                [BuildingReading(b, t(k), float(fleet.temp_setpoint_c[i]), None)
                 for i, b in enumerate(org.building_ids)],
                wall=wall_at(t(k) + timedelta(seconds=1)))
            assert worker.decide_due(decide_at(k)) == [(sid, k)]
        with db.read() as session:
            rows = repo.steps_of(session=session, session_id=sid, before_k=12)
        hvac = np.array([repo.step_hvac_on(r, fleet.size) for r in rows])
        return spell_lengths_steps(hvac)

    inner = [s for s in spells(30.0) if not s[3] and not s[4]]
    assert inner and min(length for _, length, *_ in inner) >= 3
    free = [s for s in spells(None) if not s[3] and not s[4]]
    assert free and min(length for _, length, *_ in free) < 3
