"""Live sessions (docs/live.md, The session; Telemetry in): creation checks the fleet,
the source and its Delta Q, the control (as a run's), calibrates the daily target and
audits in its transaction; ingestion is idempotent, refuses a changed value (409) and
bad readings by name (422) storing nothing of the request, and counts accepted,
duplicates and late readings. On SQLite and PostgreSQL."""

from __future__ import annotations

from datetime import timedelta

import pytest
from sqlalchemy import select

from dpflex.core.errors import (
    ConflictError,
    InvalidParameterError,
    NotFoundError,
    PrivacyBudgetNotSetError,
)
from dpflex.core.privacy import calibrated_spec
from dpflex.services import live_sessions as live
from dpflex.services.live_sessions import BuildingReading, MeterReading
from dpflex.storage.models import (
    AuditRow,
    LiveBuildingReadingRow,
    LiveMeterReadingRow,
    LiveSessionRow,
)
from live_backend_support import (
    SPEED,
    START,
    WALL0,
    count,
    create,
    make_org,
    request,
    t,
    wall_at,
)
from service_fixtures import backend, db, settings  # noqa: F401  (fixtures)


def test_a_session_is_created_calibrated_and_audited_in_its_transaction(db):  # noqa: F811
    org = make_org(db)
    view = create(db, org)
    assert view.status == "running" and view.mode == "dispatch" and view.steps == 12
    assert view.start_at == START and view.now == START and view.speed == SPEED
    # a daily target of 50 at the organisation's delta over 144 private ten-minute steps
    # (no location), calibrated as a run's (docs/privacy.md, Calibration)
    assert view.steps_per_day_private == 144
    assert view.noise_scale_kw == calibrated_spec(50.0, 1e-6, 1.0, 144).noise_scale_kw
    assert view.epsilon_per_step == pytest.approx(1.0 / view.noise_scale_kw)
    assert view.seeded and view.public_url_path is None  # a seeded session has no link
    assert view.command_ttl_s == 600.0 and view.cutoff_offset_s == 30.0
    with db.read() as session:
        entries = list(session.scalars(select(AuditRow).where(
            AuditRow.action == "live_session_created")))
    assert [e.target for e in entries] == [f"live session {view.id}"]
    assert entries[0].detail["fleet_id"] == org.fleet_id
    unseeded = create(db, org, seed=None)
    assert unseeded.public_url_path is not None and unseeded.has_public_link
    assert live.get_session(db, org.org_id, view.id, wall=WALL0).id == view.id
    assert [v.id for v in live.list_sessions(db, org.org_id, wall=WALL0)] == [unseeded.id,
                                                                              view.id]


def test_a_failing_audit_stores_no_session(db, monkeypatch):  # noqa: F811
    org = make_org(db)

    def broken(*_a, **_k):
        raise RuntimeError("audit log down")

    monkeypatch.setattr(live, "record", broken)
    with pytest.raises(RuntimeError):
        create(db, org)
    assert count(db, LiveSessionRow) == 0


def test_creation_refuses_by_name(db):  # noqa: F811
    org = make_org(db)
    other = make_org(db, email="other@live.example")
    with pytest.raises(NotFoundError) as err:
        create(db, org, fleet_id=other.fleet_id)
    assert err.value.field == "fleet_id"
    with pytest.raises(NotFoundError) as err:
        create(db, org, pv_source_id=other.source_id)
    assert err.value.field == "pv_source_id"
    bad = {
        "control.horizon_steps": {"control": {"horizon_steps": 0}},
        "control.forecast": {"control": {"forecast": "perfect"}},
        "control.nonsense": {"control": {"nonsense": 1}},
        "step_minutes": {"step_minutes": 7},
        "start_at": {"start_at": START + timedelta(minutes=3)},
        "cutoff_offset_s": {"cutoff_offset_s": 301},
        "offline_after_steps": {"stale_after_steps": 3, "offline_after_steps": 2},
        "mode": {"mode": "live"},
        "epsilon_per_day": {"epsilon_per_day": -1.0},
    }
    for field, extra in bad.items():
        with pytest.raises(InvalidParameterError) as err:
            create(db, org, **extra)
        assert err.value.parameter == field, (field, err.value)
    assert count(db, LiveSessionRow) == 0


def test_a_source_without_sensitivity_or_an_org_without_budget_is_refused(db):  # noqa: F811
    no_dq = make_org(db, sensitivity_kw=None)
    with pytest.raises(ConflictError) as err:
        create(db, no_dq)
    assert err.value.field == "pv_source_id" and "sensitivity" in err.value.detail
    no_budget = make_org(db, budget=None, email="nobudget@live.example")
    with pytest.raises(PrivacyBudgetNotSetError):
        create(db, no_budget)
    assert count(db, LiveSessionRow) == 0


def test_the_default_start_is_the_next_step_boundary_and_scheduled(db):  # noqa: F811
    org = make_org(db)
    view = live.create_session(db, org.org_id, org.user_id,
                               request(org, start_at=None, speed=None), wall=WALL0)
    assert view.start_at == WALL0.replace(minute=10, second=0)
    assert view.status == "scheduled" and view.next_step == 0


# --- telemetry -----------------------------------------------------------------------


def _b(bid, k, temp=24.0, hvac=1, late_s=0.0):
    return BuildingReading(bid, t(k) + timedelta(seconds=late_s), temp, hvac)


def test_ingest_is_idempotent_and_a_changed_value_is_refused(db):  # noqa: F811
    org = make_org(db)
    view = create(db, org)
    b0, b1 = org.building_ids[:2]
    wall = wall_at(t(1) + timedelta(seconds=5))
    first = live.ingest_telemetry(db, org.org_id, view.id,
                                  [MeterReading(t(0), 10.0, 30.0, 800.0)],
                                  [_b(b0, 1), _b(b1, 1, 23.5, 0)], wall=wall)
    assert first.as_dict() == {"accepted": 3, "duplicates": 0, "late": 0}
    again = live.ingest_telemetry(db, org.org_id, view.id,
                                  [MeterReading(t(0), 10.0, 30.0, 800.0)],
                                  [_b(b0, 1), _b(b1, 1, 23.5, 0)], wall=wall)
    assert again.as_dict() == {"accepted": 0, "duplicates": 3, "late": 0}
    with pytest.raises(ConflictError) as err:  # 409 naming the building and instant
        live.ingest_telemetry(db, org.org_id, view.id, [],
                              [_b(b1, 1, 23.5, 1), _b(org.building_ids[2], 1)], wall=wall)
    assert repr(b1) in err.value.detail and t(1).isoformat() in err.value.detail
    with pytest.raises(ConflictError) as err:
        live.ingest_telemetry(db, org.org_id, view.id,
                              [MeterReading(t(0), 10.5, 30.0, 800.0)], [], wall=wall)
    assert t(0).isoformat() in err.value.detail
    # nothing of the refused requests was stored (the third building's reading neither)
    assert count(db, LiveBuildingReadingRow) == 2 and count(db, LiveMeterReadingRow) == 1
    with pytest.raises(ConflictError):  # one request holding two values for one key
        live.ingest_telemetry(db, org.org_id, view.id, [],
                              [_b(b0, 0, 24.0), _b(b0, 0, 25.0)], wall=wall)
    assert count(db, LiveBuildingReadingRow) == 2


def test_bad_readings_are_refused_by_name_and_nothing_is_stored(db):  # noqa: F811
    org = make_org(db)
    view = create(db, org)
    b0 = org.building_ids[0]
    wall = wall_at(t(2))
    good = _b(b0, 1)
    cases = {
        "buildings[1].building_id": ([], [good, _b("nobody", 1)]),
        "buildings[1].temp_indoor_c": ([], [good, _b(b0, 2, temp=400.0)]),
        "buildings[1].hvac_on": ([], [good, _b(b0, 2, hvac=3)]),
        "buildings[1].valid_at": ([], [good, _b(b0, 2, late_s=1.0)]),  # later than now
        "meter[0].valid_at": ([MeterReading(t(0) + timedelta(minutes=1), 1.0, 20.0, 0.0)],
                              [good]),
        "meter[0].ghi_w_m2": ([MeterReading(t(0), 1.0, 20.0, 5000.0)], [good]),
        "meter[0].temp_outdoor_c": ([MeterReading(t(0), 1.0, 99.0, 0.0)], [good]),
    }
    for field, (meter, buildings) in cases.items():
        with pytest.raises(InvalidParameterError) as err:
            live.ingest_telemetry(db, org.org_id, view.id, meter, buildings, wall=wall)
        assert err.value.parameter == field, (field, err.value)
        if field.startswith("buildings") and field != "buildings[1].building_id":
            assert repr(b0) in err.value.detail  # names the building
    assert count(db, LiveBuildingReadingRow) == 0 and count(db, LiveMeterReadingRow) == 0
    with pytest.raises(NotFoundError):
        live.ingest_telemetry(db, org.org_id + 999, view.id, [], [good], wall=wall)


def test_readings_for_a_step_past_its_cutoff_are_counted_late(db):  # noqa: F811
    org = make_org(db)
    view = create(db, org)  # cut-off 30 s after each step start
    b0, b1 = org.building_ids[:2]
    on_time = live.ingest_telemetry(db, org.org_id, view.id, [], [_b(b0, 1)],
                                    wall=wall_at(t(1) + timedelta(seconds=30)))
    assert on_time.late == 0  # recorded at the cut-off itself: still in time
    late = live.ingest_telemetry(
        db, org.org_id, view.id, [MeterReading(t(0), 5.0, 25.0, 100.0)],
        [_b(b1, 1), _b(b1, 2, late_s=-60.0)], wall=wall_at(t(2) - timedelta(seconds=1)))
    # b1 at t_1 missed c_1; the meter row of step 0 (for the release at c_1) too; b1's
    # reading one minute before t_2 is for step 2, in time
    assert late.as_dict() == {"accepted": 3, "duplicates": 0, "late": 2}
    with db.read() as session:
        recorded = sorted(r.recorded_at for r in session.scalars(select(LiveBuildingReadingRow)))
    assert recorded[0] < recorded[-1]  # recorded_at is the session's now at arrival


def test_a_stopped_session_takes_no_telemetry_and_cannot_change(db):  # noqa: F811
    org = make_org(db)
    view = create(db, org)
    shadow = live.update_session(db, org.org_id, org.user_id, view.id, mode="shadow",
                                 wall=WALL0)
    assert shadow.mode == "shadow"
    stopped = live.update_session(db, org.org_id, org.user_id, view.id, stop=True, wall=WALL0)
    assert stopped.status == "stopped" and stopped.stopped_at is not None
    with pytest.raises(ConflictError):
        live.ingest_telemetry(db, org.org_id, view.id, [], [_b(org.building_ids[0], 0)],
                              wall=WALL0)
    with pytest.raises(ConflictError):
        live.update_session(db, org.org_id, org.user_id, view.id, mode="dispatch", wall=WALL0)
    live.delete_session(db, org.org_id, org.user_id, view.id)
    with pytest.raises(NotFoundError):
        live.get_session(db, org.org_id, view.id)
    with db.read() as session:
        actions = [a.action for a in session.scalars(select(AuditRow).order_by(AuditRow.id))
                   if a.action.startswith("live_session")]
    assert actions == ["live_session_created", "live_session_changed",
                       "live_session_changed", "live_session_deleted"]


def test_the_same_readings_sent_twice_at_once_are_stored_once(db):  # noqa: F811
    import threading

    org = make_org(db)
    view = create(db, org)
    readings = [_b(b, 1) for b in org.building_ids]
    meter = [MeterReading(t(0), 10.0, 30.0, 800.0)]
    wall = wall_at(t(1) + timedelta(seconds=5))
    gate = threading.Barrier(4)
    results: list = []

    def send() -> None:
        gate.wait()
        results.append(live.ingest_telemetry(db, org.org_id, view.id, meter, readings,
                                             wall=wall))

    threads = [threading.Thread(target=send) for _ in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    n = len(readings) + 1
    assert sorted(r.accepted for r in results) == [0, 0, 0, n]
    assert sum(r.duplicates for r in results) == 3 * n
    assert count(db, LiveBuildingReadingRow) == n - 1 and count(db, LiveMeterReadingRow) == 1
