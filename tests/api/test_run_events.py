"""``GET /api/runs/{id}/events``: a run's progress and end as server-sent events, followed
over a real uvicorn server while a real worker (in this process) computes the run."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from dpflex.config import Settings
from dpflex.storage.database import Database
from dpflex.worker.queue import RunQueue
from dpflex.worker.runner import RunWorker
from service_support import (
    InProcessUvicorn,
    bearer,
    create_key,
    fleet_csv,
    migrated_settings,
    profile_csv,
    run_body,
)

STEPS = 6


@pytest.fixture
def settings(tmp_path: Path) -> Iterator[Settings]:
    with migrated_settings("sqlite", tmp_path, embedded_worker=False, heartbeat_s=0.0) as s:
        yield s


def _events(lines: Iterator[str]) -> Iterator[tuple[str, dict[str, Any]]]:
    event = None
    for line in lines:
        if line.startswith("event: "):
            event = line.removeprefix("event: ")
        elif line.startswith("data: ") and event is not None:
            yield event, json.loads(line.removeprefix("data: "))
            event = None


def _process(settings: Settings, run_id: int) -> None:
    db = Database.from_settings(settings)
    queue = RunQueue.from_settings(settings)
    try:
        RunWorker(db=db, queue=queue, settings=settings).process(run_id)
    finally:
        queue.close()
        db.dispose()


def test_the_event_stream_follows_a_run_to_its_end(settings: Settings) -> None:
    key = create_key(settings)
    with InProcessUvicorn(settings) as srv, httpx.Client(base_url=srv.url, timeout=60,
                                                         headers=bearer(key)) as c:
        fleet = c.post("/api/fleets", files={"file": ("f.csv", fleet_csv(3), "text/csv")})
        profile = c.post("/api/profiles", files={"file": ("p.csv", profile_csv(3), "text/csv")})
        made = c.post("/api/runs", json=run_body(fleet.json()["id"], profile.json()["id"],
                                                 steps=STEPS))
        run_id = made.json()["id"]
        assert made.headers["location"] == f"/api/runs/{run_id}"
        seen: list[tuple[str, dict[str, Any]]] = []
        with c.stream("GET", f"/api/runs/{run_id}/events") as r:
            assert r.status_code == 200
            assert r.headers["content-type"].startswith("text/event-stream")
            lines = r.iter_lines()
            seen.append(next(_events(lines)))  # the queued run, before the worker starts
            worker = threading.Thread(target=_process, args=(settings, run_id))
            worker.start()
            seen += list(_events(lines))
            worker.join(timeout=120)
        assert seen[0] == ("progress", {**seen[0][1], "status": "queued", "step": 0})
        kinds = [kind for kind, _ in seen]
        assert kinds[-1] == "end" and kinds.count("end") == 1
        end = seen[-1][1]
        assert (end["status"], end["step"], end["steps"]) == ("succeeded", STEPS, STEPS)
        assert end["elapsed_s"] is not None and end["elapsed_s"] >= 0
        steps = [data["step"] for _, data in seen]
        assert steps == sorted(steps)  # never backwards
        assert "running" in {data["status"] for _, data in seen} or len(seen) >= 2
        assert c.get(r"/api/runs/999999/events").status_code == 404
        other = create_key(settings, email="boss@other.example", org="Other")
        assert c.get(f"/api/runs/{run_id}/events",
                     headers=bearer(other)).status_code == 404  # another organisation's run
