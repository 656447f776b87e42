"""A plant attached to a scheduled session waits for it to run, reading it again, so an
operator's start (docs/live.md, Starting a session: t_0 moves) gives the plant the moved
t_0, not the one it first read. A real server (uvicorn in this process) and the plant's
own client."""

from __future__ import annotations

import io
import threading
import time
from datetime import UTC, datetime, timedelta
from typing import Any

import httpx

from dpflex.plant.client import LiveClient
from dpflex.plant.faults import FaultInjector, FaultSpec
from dpflex.plant.model import PlantModel
from dpflex.plant.runner import PlantRunner
from live_api_support import N_BUILDINGS, make_world, session_body
from live_plant_support import wait_until
from service_support import (
    InProcessUvicorn,
    bearer,
    create_key,
    migrated_settings,
    small_fleet,
    small_profile,
)


def _in_a_minutes_first_half() -> None:
    """1 to 20 s into a wall minute: a one-minute step's cut-off (30 s in) is ahead, so a
    start now begins at the minute under way."""
    while not 1 <= datetime.now(UTC).second <= 20:
        time.sleep(0.5)


def test_a_plant_waits_while_scheduled_and_takes_the_moved_start(tmp_path):
    with migrated_settings("sqlite", tmp_path, embedded_worker=False) as settings:
        key = create_key(settings)
        with InProcessUvicorn(settings) as srv, httpx.Client(
                base_url=srv.url, timeout=60, headers=bearer(key)) as c:
            world = make_world(c)
            tomorrow = (datetime.now(UTC) + timedelta(days=1)).replace(second=0,
                                                                        microsecond=0)
            made = c.post("/api/live", json=session_body(
                world, clock=None, start_at=tomorrow.isoformat(), step_minutes=1,
                cutoff_offset_s=30.0)).json()
            stop = threading.Event()
            runner = PlantRunner(LiveClient(srv.url, key), made["id"],
                                 PlantModel(small_fleet(N_BUILDINGS), small_profile(
                                     N_BUILDINGS, 1, 5)),
                                 FaultInjector(FaultSpec(seed=1)), stop=stop,
                                 out=io.StringIO(), errors=io.StringIO(), poll_s=0.05)
            got: dict[str, Any] = {}
            waiting = threading.Thread(target=lambda: got.update(clock=runner._wait_for_clock()))
            waiting.start()
            try:
                wait_until("the plant read the session", lambda: runner.status == "scheduled",
                           timeout_s=60)
                waiting.join(timeout=0.5)
                assert waiting.is_alive(), "the plant took a scheduled session's t_0"
                _in_a_minutes_first_half()
                started = c.patch(f"/api/live/{made['id']}", json={"start": True})
                assert started.status_code == 200, started.text
                waiting.join(timeout=60)  # a hang guard
                assert not waiting.is_alive()
            finally:
                stop.set()
                waiting.join(timeout=10)
            clock = got["clock"]
            assert clock is not None
            assert clock.start_at == datetime.fromisoformat(started.json()["start_at"])
            assert clock.start_at < tomorrow
