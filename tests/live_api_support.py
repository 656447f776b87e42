"""Shared set-up of the live-session API and CLI tests: a fleet, a PV source with its
Delta Q and the organisation's budget made through the API, a session body on a clock
running at the wall clock's pace from a t_0 in the past, and the wall instants at which
its steps are due, so that a test decides steps with the service's own function at an
injected instant instead of sleeping."""

from __future__ import annotations

from datetime import datetime, timedelta
from typing import Any

from dpflex.config import Settings
from dpflex.services.live_steps import decide_due_steps
from dpflex.storage.database import Database
from dpflex.storage.models import LiveSessionRow
from service_support import fleet_csv

START = "2024-07-01T12:00:00Z"
STEP_MINUTES = 10
SPEED = 1.0
"""Session seconds per wall second."""
CUTOFF_OFFSET_S = 300.0
"""The cut-off of step k is t_k + 5 min (the latest the API allows for 10-minute steps):
step 0's is five minutes of wall time after the session is made, room enough for a test's
readings to arrive before it however loaded the machine."""
N_BUILDINGS = 4


def make_world(client: Any) -> dict[str, Any]:
    """Upload a fleet, create a PV source with ΔQ = 1 kW and set the budget (as an
    admin); the ids and the fleet's building ids."""
    fleet = client.post("/api/fleets", files={"file": ("f.csv", fleet_csv(N_BUILDINGS),
                                                       "text/csv")})
    assert fleet.status_code == 201, fleet.text
    source = client.post("/api/pv-sources", json={"name": "feeder 7", "sensitivity_kw": 1.0})
    assert source.status_code == 201, source.text
    budget = client.patch("/api/organisation", json={"privacy_budget_epsilon_per_day": 1e6})
    assert budget.status_code == 200, budget.text
    buildings = client.get(f"/api/fleets/{fleet.json()['id']}/buildings").json()["buildings"]
    return {"fleet_id": fleet.json()["id"], "pv_source_id": source.json()["id"],
            "building_ids": [b["building_id"] for b in buildings]}


def session_body(world: dict[str, Any], **extra: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "fleet_id": world["fleet_id"], "pv_source_id": world["pv_source_id"],
        "privacy": {"epsilon_per_day": 50.0, "delta": 1e-6, "seed": 11},
        "control": {"controller": "greedy", "forecast": "persistence", "horizon_steps": 3},
        "step_minutes": STEP_MINUTES, "start_at": START, "steps": 6,
        "clock": {"speed": SPEED}, "mode": "dispatch", "cutoff_offset_s": CUTOFF_OFFSET_S,
    }
    body.update(extra)
    return body


def t(k: int) -> str:
    """t_k of the tests' sessions, as the API writes it."""
    start = datetime.fromisoformat(START)
    return (start + timedelta(minutes=STEP_MINUTES * k)).isoformat()


def wall_origin(db: Database, session_id: int) -> datetime:
    """The wall instant the session's simulated clock started from."""
    with db.read() as session:
        row = session.get(LiveSessionRow, session_id)
        assert row is not None
        origin = row.wall_origin
    assert origin is not None
    return origin


def decide_step(db: Database, session_id: int, k: int, *, worker: str = "tests"
                ) -> list[tuple[int, int]]:
    """Decide the due steps as the worker would at the wall instant just past step k's
    cut-off (t_k + CUTOFF_OFFSET_S, session time): step k, and no later one."""
    wall = wall_origin(db, session_id) + timedelta(
        seconds=(STEP_MINUTES * 60 * k + CUTOFF_OFFSET_S + 1) / SPEED)
    return decide_due_steps(db, worker, now=wall)


def database(settings: Settings) -> Database:
    return Database.from_settings(settings)
