"""The oracle property (docs/live.md, The oracle property): fed what the simulation's
plant shows at every t_k (each unit's temperature and state, recorded before the
cut-off) and the meter's row of every step, with the same seeded noise, controller and
forecaster, a live session decides exactly what the simulation decides for the same fleet
and profile, and releases bit for bit the run's reference. Through decide_due_steps, the
services' entry point, on a simulated clock."""

from __future__ import annotations

from datetime import UTC, timedelta

import numpy as np
import pytest

from dpflex.services import live_sessions as live
from dpflex.services import live_steps as steps
from dpflex.services.live_sessions import BuildingReading, MeterReading
from dpflex.services.run_execution import execute_run
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import live_sessions as repo
from dpflex.storage.models import LiveSessionRow
from dpflex.storage.records import CONTROL, PRIVACY
from live_backend_support import SPEED, WALL0, make_org, request
from service_fixtures import backend, db, settings  # noqa: F401  (fixtures)
from service_support import small_profile

STEPS = 10


@pytest.mark.parametrize("controller", ["greedy", "miqp"])
def test_a_session_fed_the_simulations_plant_decides_what_the_simulation_does(
        db, controller):  # noqa: F811
    n = 6
    org = make_org(db, n=n)
    profile = small_profile(n, 1, 60)
    t0 = profile.timestamp[0].astimezone(UTC)
    control = {"controller": controller, "forecast": "persistence", "horizon_steps": 4}
    view = live.create_session(db, org.org_id, org.user_id, request(
        org, start_at=t0, steps=STEPS, step_minutes=60, control=control, seed=5), wall=WALL0)
    with db.read() as session:
        row = session.get(LiveSessionRow, view.id)
        assert row is not None
        spec = PRIVACY.decode(row.privacy).spec()
        fleet = fleet_repo.load_fleet(session=session, fleet_id=org.fleet_id)
    short = profile.head(STEPS)
    run = execute_run(fleet, short, spec, CONTROL.decode(row.control))
    sim = run.result

    def wall(k: int, after_s: float):
        return WALL0 + (timedelta(hours=k) + timedelta(seconds=after_s)) / SPEED

    for k in range(STEPS):
        at = t0 + timedelta(hours=k)
        meter = ([MeterReading(at - timedelta(hours=1), float(short.pv_kw[k - 1]),
                               float(short.temp_outdoor_c[k - 1]),
                               float(short.ghi_w_m2[k - 1]))] if k else [])
        buildings = [BuildingReading(b, at, float(sim.temp_indoor_c[k, j]),
                                     int(sim.hvac_on[k - 1, j]) if k else None)
                     for j, b in enumerate(org.building_ids)]
        live.ingest_telemetry(db, org.org_id, view.id, meter, buildings, wall=wall(k, 5.0))
        assert steps.decide_due_steps(db, f"oracle-{controller}", wall(k, 31.0)) == [
            (view.id, k)]
    with db.read() as session:
        rows = repo.steps_of(session=session, session_id=view.id)
    decided = np.array([repo.step_hvac_on(r, n) for r in rows])
    np.testing.assert_array_equal(decided, sim.hvac_on)
    released = [r.released_reference_kw for r in rows[1:]]
    assert released == [float(v) for v in run.release.reference_kw[:STEPS - 1]]
