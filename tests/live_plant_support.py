"""Live sessions against a real ``dpflex plant`` process (tests/plant, tests/e2e): the fleet
and profile CSV files both the server and the plant read, a session on a simulated clock,
the plant as a subprocess, and waiting on what the API says (hang guards, never speed
claims)."""

from __future__ import annotations

import contextlib
import copy
import json
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from dashboard_support import Server, dpflex_command
from service_support import fleet_csv, profile_csv

SENSITIVITY_KW = 3.0
"""ΔQ of the PV source when it has none [kW]."""
BUDGET_EPSILON_PER_DAY = 1000.0
"""The organisation's daily budget when it has none: room for every session of a module."""


@dataclass
class LiveInputs:
    """The uploaded fleet and profile, and their CSV files on disk."""

    fleet: dict[str, Any]
    profile: dict[str, Any]
    fleet_path: Path
    profile_path: Path
    source: dict[str, Any]


def upload_inputs(server: Server, folder: Path, *, n: int = 5, t_step_min: int = 10,
                  name: str = "live") -> LiveInputs:
    """A generated fleet of ``n`` and a measured July day of ``t_step_min`` steps,
    uploaded, and the same bytes written to ``folder``."""
    c = server.client
    folder.mkdir(parents=True, exist_ok=True)
    fleet_text, profile_text = fleet_csv(n), profile_csv(n, 1, t_step_min)
    fleet_path, profile_path = folder / "fleet.csv", folder / "profile.csv"
    fleet_path.write_text(fleet_text, encoding="utf-8")
    profile_path.write_text(profile_text, encoding="utf-8")
    fleet = c.post("/api/fleets", data={"name": f"{name} fleet"},
                   files={"file": ("fleet.csv", fleet_text, "text/csv")})
    assert fleet.status_code == 201, fleet.text
    profile = c.post("/api/profiles", data={"name": f"{name} profile"},
                     files={"file": ("profile.csv", profile_text, "text/csv")})
    assert profile.status_code == 201, profile.text
    # a session releases only within the organisation's budget and with the source's ΔQ
    if not c.get("/api/organisation/privacy-budget").json()["set"]:
        budget = c.patch("/api/organisation", json={
            "privacy_budget_epsilon_per_day": BUDGET_EPSILON_PER_DAY, "privacy_delta": 1e-5})
        assert budget.status_code == 200, budget.text
    sid = profile.json()["pv_source_id"]
    source = next(s for s in c.get("/api/pv-sources").json() if s["id"] == sid)
    if source["sensitivity_kw"] is None:
        patched = c.patch(f"/api/pv-sources/{sid}", json={"sensitivity_kw": SENSITIVITY_KW})
        assert patched.status_code == 200, patched.text
        source = patched.json()
    return LiveInputs(fleet.json(), profile.json(), fleet_path, profile_path, source)


def create_session(server: Server, inputs: LiveInputs, **fields: Any) -> dict[str, Any]:
    """POST /api/live on the inputs, starting at the profile's first step; ``fields``
    override the body's."""
    body: dict[str, Any] = {
        "fleet_id": inputs.fleet["id"], "pv_source_id": inputs.source["id"],
        "mode": "dispatch", "step_minutes": round(inputs.profile["step_minutes"]),
        "start_at": inputs.profile["start"],
        "privacy": {"epsilon_per_day": 10.0, "delta": 1e-5, "seed": 7},
        "control": {"controller": "greedy", "forecast": "clearsky-persistence"},
    }
    body.update(fields)
    made = server.client.post("/api/live", json=body)
    assert made.status_code in (200, 201, 202), made.text
    answer: dict[str, Any] = made.json()
    return answer


class Plant:
    """``dpflex plant`` on a session, its JSON lines in ``folder/plant.jsonl``."""

    def __init__(self, server: Server, inputs: LiveInputs, session_id: int, folder: Path,
                 *extra: str) -> None:
        """Start the plant of ``session_id`` (with ``--wait-s`` in ``extra``, one that does
        not exist yet)."""
        self.out_path = folder / f"plant-{session_id}.jsonl"
        self.err_path = folder / f"plant-{session_id}.err"
        env = {**os.environ, "DPFLEX_PLANT_KEY": server.key}
        self.out = self.out_path.open("wb")
        self.err = self.err_path.open("wb")
        self.process = subprocess.Popen(
            [*dpflex_command(), "plant", "--url", server.url, "--session", str(session_id),
             "--fleet", str(inputs.fleet_path), "--profile", str(inputs.profile_path), *extra],
            env=env, stdout=self.out, stderr=self.err)

    def records(self) -> list[dict[str, Any]]:
        if not self.out.closed:
            self.out.flush()
        return [json.loads(line) for line in self.out_path.read_text().splitlines() if line]

    def stderr(self) -> str:
        if not self.err.closed:
            self.err.flush()
        return self.err_path.read_text(errors="replace")[-4000:]

    def wait(self, timeout_s: float = 300) -> int:
        """The exit code (a hang guard)."""
        try:
            return self.process.wait(timeout=timeout_s)
        finally:
            self.close()

    def terminate(self, sig: int = signal.SIGTERM) -> None:
        if self.process.poll() is None:
            self.process.send_signal(sig)

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(timeout=30)
        self.out.close()
        self.err.close()


def warm_up(server: Server, folder: Path) -> None:
    """A session of its own through its first decision on a fresh ``server``: the first
    decision of a process imports what the forecaster needs (pvlib and scipy, seconds on a
    loaded machine), which made a first session's first steps miss their cut-off. No
    readings: the step decides with its units offline."""
    inputs = upload_inputs(server, folder, n=2, name="warm-up")
    sid = create_session(server, inputs, steps=3, clock={"speed": 60}, cutoff_offset_s=0)["id"]
    wait_until("the warm-up session's first step", lambda: [
        r for r in steps_of(server, sid) if r["status"] in ("decided", "missed")])
    stopped = server.client.patch(f"/api/live/{sid}", json={"stop": True})
    assert stopped.status_code == 200, stopped.text


class SessionIds:
    """The ids of the sessions scenarios running side by side create on one server, in
    order: ids only grow (sqlite_autoincrement), so a plant can wait for the id its session
    will get when the sessions are created in the order their ids were reserved."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.next_free: int | None = None
        self.turn = 0
        self.broken = False

    def reserve(self, server: Server) -> int:
        with self.cond:
            if self.next_free is None:
                taken = [s["id"] for s in server.client.get("/api/live").json()]
                self.next_free = self.turn = max(taken, default=0) + 1
            self.next_free += 1
            return self.next_free - 1

    @contextlib.contextmanager
    def creating(self, session_id: int) -> Iterator[None]:
        """Held while session ``session_id`` is created: after the ones reserved before it;
        a scenario that failed before its turn fails the ones after it (their ids are off)."""
        with self.cond:
            self.cond.wait_for(lambda: self.turn == session_id or self.broken)
            try:
                if self.broken:
                    raise AssertionError(f"a session before {session_id} was not created")
                yield
            except BaseException:
                self.broken = True
                raise
            finally:
                self.turn += 1
                self.cond.notify_all()

    def give_up(self, session_id: int) -> None:
        """Session ``session_id`` will not be created: the ones after it cannot be either."""
        with self.cond:
            if self.turn <= session_id:
                self.broken = True
                self.cond.notify_all()


def plant_then_session(server: Server, inputs: LiveInputs, folder: Path, *extra: str,
                       ids: SessionIds | None = None, **fields: Any
                       ) -> tuple[Plant, dict[str, Any]]:
    """Start a plant first, waiting for the next session, then create that session: the
    plant's first readings (valid at t_0) are posted at once, whatever the time a Python
    process takes to start on a loaded machine. ``ids``: the server's sessions are created
    by scenarios side by side (:class:`SideBySide`)."""
    if ids is None:
        taken = [s["id"] for s in server.client.get("/api/live").json()]
        session_id = max(taken, default=0) + 1  # ids only grow (sqlite_autoincrement)
    else:
        session_id = ids.reserve(server)
    turn = ids.creating(session_id) if ids is not None else contextlib.nullcontext()
    plant = None
    try:
        plant = Plant(server, inputs, session_id, folder, "--wait-s", "600", *extra)
        wait_until("the plant waiting for its session", lambda: any(
            r.get("event") == "waiting" for r in plant.records()), timeout_s=300)
        with turn:
            session = create_session(server, inputs, **fields)
        assert session["id"] == session_id, session
    except BaseException:
        if ids is not None:
            ids.give_up(session_id)
        if plant is not None:
            plant.close()
        raise
    return plant, session


def session_in_turn(server: Server, inputs: LiveInputs, ids: SessionIds | None = None,
                    **fields: Any) -> dict[str, Any]:
    """:func:`create_session`, in its turn among scenarios side by side (``ids``)."""
    if ids is None:
        return create_session(server, inputs, **fields)
    session_id = ids.reserve(server)
    with ids.creating(session_id):
        session = create_session(server, inputs, **fields)
    assert session["id"] == session_id, session
    return session


def own_client(server: Any) -> Any:
    """A shallow copy of ``server`` (a :class:`Server` or any object with ``url``, ``key``
    and ``client``) with its own HTTP client, for one scenario's thread; close its
    ``client`` when done."""
    view = copy.copy(server)
    view.client = httpx.Client(base_url=server.url, timeout=30,
                               headers=dict(server.client.headers),
                               limits=httpx.Limits(keepalive_expiry=1.0))
    return view


@dataclass
class Scenario:
    """A scenario started by :class:`SideBySide`."""

    name: str
    future: Future[Any]

    def outcome(self, timeout_s: float = 1800) -> Any:
        """What the scenario returned, or the exception it raised, in the test that calls
        it (a hang guard, not a speed claim)."""
        return self.future.result(timeout=timeout_s)


class SideBySide:
    """The live scenarios a module's selected tests use, started together, each in its
    own thread: their simulated clocks run at the same time, so the module takes about as
    long as its longest scenario, not the sum. A scenario is a function of (``server``
    with its own HTTP client, or None; its folder; the :class:`SessionIds` its sessions on
    ``server`` are created through); a test takes its outcome (or the exception it
    raised) with :meth:`Scenario.outcome` and asserts on it. A scenario no selected test
    uses (a fixture of its name) is not started."""

    def __init__(self, request: pytest.FixtureRequest, scenarios: dict[str, Callable[..., Any]],
                 tmp_path_factory: pytest.TempPathFactory, server: Any = None) -> None:
        used = {name for item in request.session.items
                if getattr(item, "module", None) is request.module
                for name in getattr(item, "fixturenames", ())}
        wanted = {name: fn for name, fn in scenarios.items() if name in used}
        self.server = server
        self.ids = SessionIds()
        self.pool = ThreadPoolExecutor(max_workers=max(1, len(wanted)),
                                       thread_name_prefix="live-scenario")
        self.futures: dict[str, Future[Any]] = {
            name: self.pool.submit(self._run, fn, tmp_path_factory.mktemp(name))
            for name, fn in wanted.items()}

    def _run(self, scenario: Callable[..., Any], folder: Path) -> Any:
        view = None if self.server is None else own_client(self.server)
        try:
            return scenario(view, folder, self.ids)
        finally:
            if view is not None:
                view.client.close()

    def scenario(self, name: str) -> Scenario:
        """Scenario ``name``, for its test to take the outcome of (the fixture of that
        name)."""
        return Scenario(name, self.futures[name])

    def close(self) -> None:
        self.pool.shutdown(wait=True)


def wait_until(what: str, check: Callable[[], Any], timeout_s: float = 300,
               every_s: float = 0.2) -> Any:
    """Call ``check`` until it returns something truthy and return it (a hang guard, not
    a speed claim)."""
    deadline = time.monotonic() + timeout_s
    while True:
        got = check()
        if got:
            return got
        if time.monotonic() > deadline:
            raise AssertionError(f"timeout waiting for {what}; last: {got!r}")
        time.sleep(every_s)


def steps_of(server: Server, session_id: int) -> list[dict[str, Any]]:
    answer = server.client.get(f"/api/live/{session_id}/steps")
    assert answer.status_code == 200, answer.text
    body = answer.json()
    return list(body["steps"] if isinstance(body, dict) else body)


def all_commands(server: Server, session_id: int) -> list[dict[str, Any]]:
    since, out = 0, []
    while True:
        page = server.client.get(f"/api/live/{session_id}/commands", params={"since": since})
        assert page.status_code == 200, page.text
        body = page.json()
        out += body["commands"]
        if not body["commands"] or body["next_since"] == since:
            return out
        since = body["next_since"]
