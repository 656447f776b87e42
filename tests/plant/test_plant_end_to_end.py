"""A live session against a real plant (docs/live.md): ``dpflex serve`` (with its worker
and live ticker), and ``dpflex plant`` as a separate process posting telemetry over HTTP
and applying the commands it hears.

- The oracle property: perfect telemetry, the meter's rows of every step, seeded noise and
  the same controller and forecaster: the session decides exactly what ``dpflex simulate``
  decides for the same fleet, profile and seed.
- Faults: with 5 % of the readings dropped units go stale and the session keeps deciding;
  with the plant killed the units go stale, then offline, and alarms are raised.

The five scenarios run side by side on one server (:class:`SideBySide`: the module takes
as long as the longest, not the sum), each with its own plant and session.

Timing never decides an outcome: the plant is started first and waits for its session, so
its first readings go out as the session starts; the simulated clock runs at 15-20x (a
10-minute step is 30-40 s of wall time), the cut-off is half a step after each boundary
(15-20 s of wall time for a post to arrive, on a loaded 2-core machine the server has
taken 5 s to answer) and the greedy controller decides in milliseconds, leaving another
half step for the commands to reach the plant; every wait is a hang guard on what the API
says, never a wall-clock assertion.
"""

from __future__ import annotations

import csv
import signal
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dashboard_support import Server
from live_plant_support import (
    Plant,
    Scenario,
    SessionIds,
    SideBySide,
    all_commands,
    plant_then_session,
    session_in_turn,
    steps_of,
    upload_inputs,
    wait_until,
    warm_up,
)

# one xdist worker runs the module (its scenarios start together, on the module's server)
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("live")]

STEP_MIN = 10
HALF_STEP_S = STEP_MIN * 60 / 2


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    srv = Server(tmp_path_factory.mktemp("plant-e2e"))
    try:
        warm_up(srv, tmp_path_factory.mktemp("warm-up"))
        yield srv
    finally:
        srv.stop()


def _session(server: Server, session_id: int) -> dict:
    return server.client.get(f"/api/live/{session_id}").json()


def _simulated(tmp_path: Path, inputs, steps: int, seed: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """(steps, N) hvac_on and temperatures at each step's start of ``dpflex simulate`` on
    the same fleet, profile and seed."""
    from dpflex import cli

    out = tmp_path / "simulated"
    code = cli.main(["simulate", "--fleet", str(inputs.fleet_path), "--profile",
                     str(inputs.profile_path), "--steps", str(steps), "--epsilon-per-day",
                     "10", "--delta", "1e-5", "--sensitivity-kw",
                     repr(float(inputs.source["sensitivity_kw"])), "--seed", str(seed),
                     "--controller", "greedy", "--forecast", "clearsky-persistence",
                     "--out", str(out), "--quiet"])
    assert code == 0
    ids = [row["building_id"] for row in csv.DictReader((out / "fleet.csv").open())]
    decisions = np.zeros((steps, len(ids)), dtype=np.int8)
    temps = np.zeros((steps, len(ids)))
    for row in csv.DictReader((out / "buildings.csv").open()):
        k, j = int(row["step"]), ids.index(row["building_id"])
        decisions[k, j] = int(row["hvac_on"])
        temps[k, j] = float(row["temp_indoor_c"])
    return decisions, temps


def _commanded(commands: list[dict], ids: list[str], start: datetime, steps: int
               ) -> np.ndarray:
    """(steps, N) hvac_on of the session's commands (-1 where none was sent)."""
    out = np.full((steps, len(ids)), -1, dtype=np.int8)
    step_s = STEP_MIN * 60
    for c in commands:
        k = round((datetime.fromisoformat(c["valid_from"]) - start).total_seconds() / step_s)
        assert out[k, ids.index(c["building_id"])] == -1, f"two commands for {c}"
        out[k, ids.index(c["building_id"])] = int(c["hvac_on"])
    return out


# --- the scenarios (each in its own thread, all started with the module) ---------------


def _oracle(server: Server, folder: Path, ids: SessionIds) -> dict[str, Any]:
    steps, seed = 3, 7
    inputs = upload_inputs(server, folder, n=5, name="oracle")
    plant, session = plant_then_session(
        server, inputs, folder, steps=steps, clock={"speed": 15}, cutoff_offset_s=HALF_STEP_S,
        deadline_s=5.0, privacy={"epsilon_per_day": 10.0, "delta": 1e-5, "seed": seed},
        ids=ids)
    assert plant.wait(timeout_s=600) == 0, plant.stderr()
    return {"steps": steps, "seed": seed, "inputs": inputs, "records": plant.records(),
            "rows": steps_of(server, session["id"]),
            "commands": all_commands(server, session["id"])}


def _drops(server: Server, folder: Path, ids: SessionIds) -> dict[str, Any]:
    steps = 4
    inputs = upload_inputs(server, folder, n=20, name="drops")
    plant, session = plant_then_session(
        server, inputs, folder, "--drop-rate", "0.05", "--seed", "21", "--duplicate-rate",
        "0.3", steps=steps, clock={"speed": 15}, cutoff_offset_s=HALF_STEP_S,
        stale_after_steps=1, offline_after_steps=3, ids=ids)
    assert plant.wait(timeout_s=900) == 0, plant.stderr()
    return {"steps": steps, "records": plant.records(), "rows": steps_of(server, session["id"])}


def _killed(server: Server, folder: Path, ids: SessionIds) -> dict[str, Any]:
    steps = 12
    inputs = upload_inputs(server, folder, n=5, name="killed")
    session = session_in_turn(server, inputs, ids, steps=steps, clock={"speed": 20},
                              cutoff_offset_s=HALF_STEP_S, stale_after_steps=1,
                              offline_after_steps=2)
    sid = session["id"]
    plant = Plant(server, inputs, sid, folder)
    try:
        wait_until("the first decided step", lambda: [
            r for r in steps_of(server, sid) if r["status"] == "decided"])
        plant.terminate(signal.SIGKILL)
        plant.process.wait(timeout=30)
    finally:
        plant.close()
    killed_at = len(steps_of(server, sid))
    status = wait_until("every unit offline", lambda: (
        s if (s := server.client.get(f"/api/live/{sid}/status").json())["units_offline"]
        == 5 else None), timeout_s=600)
    rows = steps_of(server, sid)
    stopped = server.client.patch(f"/api/live/{sid}", json={"stop": True})
    return {"killed_at": killed_at, "status": status, "rows": rows, "stopped": stopped}


def _sigterm(server: Server, folder: Path, ids: SessionIds) -> dict[str, Any]:
    inputs = upload_inputs(server, folder, n=3, name="sigterm")
    session = session_in_turn(server, inputs, ids, steps=20, clock={"speed": 60},
                              cutoff_offset_s=HALF_STEP_S)
    plant = Plant(server, inputs, session["id"], folder)
    try:
        wait_until("a finished step", lambda: [r for r in plant.records() if "step" in r])
        plant.terminate(signal.SIGTERM)
        code = plant.process.wait(timeout=60)
    finally:
        plant.close()
    server.client.patch(f"/api/live/{session['id']}", json={"stop": True})
    return {"code": code, "stderr": plant.stderr(), "records": plant.records()}


def _stopped(server: Server, folder: Path, ids: SessionIds) -> dict[str, Any]:
    inputs = upload_inputs(server, folder, n=3, name="stopped")
    session = session_in_turn(server, inputs, ids, steps=50, clock={"speed": 60},
                              cutoff_offset_s=HALF_STEP_S)
    plant = Plant(server, inputs, session["id"], folder)
    try:
        wait_until("a finished step", lambda: [r for r in plant.records() if "step" in r])
        stop = server.client.patch(f"/api/live/{session['id']}", json={"stop": True})
        code = plant.process.wait(timeout=120)
    finally:
        plant.close()
    return {"stop_status": stop.status_code, "code": code, "stderr": plant.stderr(),
            "records": plant.records(), "session": _session(server, session["id"])}


SCENARIOS = {"oracle_run": _oracle, "drops_run": _drops, "killed_run": _killed,
             "sigterm_run": _sigterm, "stopped_run": _stopped}


@pytest.fixture(scope="module")
def side(request: pytest.FixtureRequest, server: Server,
         tmp_path_factory: pytest.TempPathFactory) -> Iterator[SideBySide]:
    started = SideBySide(request, SCENARIOS, tmp_path_factory, server)
    try:
        yield started
    finally:
        started.close()


@pytest.fixture
def oracle_run(side: SideBySide) -> Scenario:
    return side.scenario("oracle_run")


@pytest.fixture
def drops_run(side: SideBySide) -> Scenario:
    return side.scenario("drops_run")


@pytest.fixture
def killed_run(side: SideBySide) -> Scenario:
    return side.scenario("killed_run")


@pytest.fixture
def sigterm_run(side: SideBySide) -> Scenario:
    return side.scenario("sigterm_run")


@pytest.fixture
def stopped_run(side: SideBySide) -> Scenario:
    return side.scenario("stopped_run")


# --- the claims ------------------------------------------------------------------------


def test_with_perfect_telemetry_the_session_decides_what_simulate_decides(oracle_run, tmp_path):
    oracle = oracle_run.outcome()
    steps, seed, inputs, records = oracle["steps"], oracle["seed"], oracle["inputs"], \
        oracle["records"]
    done = [r for r in records if "step" in r]
    assert [r["step"] for r in done] == list(range(steps)), records
    # every unit held its command over every step (none fell back to its thermostat)
    assert all(r["thermostat"] == 0 and r["readings_dropped"] == 0 for r in done), done
    rows = oracle["rows"]
    assert [r["status"] for r in rows] == ["decided"] * steps, rows
    ids = [row["building_id"] for row in csv.DictReader(inputs.fleet_path.open())]
    start = datetime.fromisoformat(inputs.profile["start"])
    got = _commanded(oracle["commands"], ids, start, steps)
    want, temps = _simulated(tmp_path, inputs, steps, seed)
    assert np.array_equal(got, want), (got, want)
    # the plant's buildings were where the simulation's were at every step start (the
    # export's 12 significant digits: 1e-9 °C)
    np.testing.assert_allclose([r["temp_mean_c"] for r in done], temps.mean(axis=1),
                               rtol=0, atol=1e-9)
    assert 0 < want.sum() < want.size  # decisions that tell the two apart


def test_dropped_readings_make_units_stale_and_the_session_keeps_deciding(drops_run):
    """Seed 21 drops 9 of the 100 readings of 20 buildings over t_0..t_4, none at t_0, and
    two in a row of one building (t_2, t_3): stale at step 3 (no reading for two steps,
    stale_after_steps = 1); one post goes twice."""
    drops = drops_run.outcome()
    steps, records = drops["steps"], drops["records"]
    done = [r for r in records if "step" in r]
    assert sum(r["readings_dropped"] for r in done) > 0, records
    end = records[-1]
    assert end["event"] == "end" and end["telemetry"]["duplicates"] > 0, end
    rows = drops["rows"]
    assert [r["status"] for r in rows] == ["decided"] * steps, rows
    assert [r["units_stale"] for r in rows] == [0, 0, 0, 1], rows
    assert all(r["units_offline"] == 0 for r in rows), rows


def test_a_killed_plant_leaves_units_stale_then_offline_with_alarms(killed_run):
    killed = killed_run.outcome()
    status, rows = killed["status"], killed["rows"]
    assert status["alarms"], status
    later = [r for r in rows[killed["killed_at"]:] if r["status"] == "decided"]
    assert any(r["units_stale"] == 5 for r in later), rows
    assert any(r["units_offline"] == 5 for r in later), rows
    assert killed["stopped"].status_code == 200, killed["stopped"].text


def test_sigterm_ends_the_plant_cleanly(sigterm_run):
    sigterm = sigterm_run.outcome()
    assert sigterm["code"] == 0, sigterm["stderr"]
    end = sigterm["records"][-1]
    assert end["event"] == "end" and end["reason"] == "signal", end


def test_the_plant_ends_when_the_session_is_stopped(stopped_run):
    stopped = stopped_run.outcome()
    assert stopped["stop_status"] == 200
    assert stopped["code"] == 0, stopped["stderr"]
    end = stopped["records"][-1]
    assert end["event"] == "end" and end["reason"] == "session stopped", end
    assert stopped["session"]["status"] == "stopped"
