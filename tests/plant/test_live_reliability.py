"""The reliability claims of live dispatch (docs/live.md, Deciding step k; Workers and
storage), end to end: real ``dpflex serve`` and ``dpflex worker`` processes, a real
``dpflex plant`` process, a simulated clock.

- A worker killed (SIGKILL) while it holds a step's lease, in the middle of that step's
  commit: another worker takes the step over once the lease expires; a worker whose
  commit is held up past its lease until another took the step over writes nothing;
  every step is settled once, every decided step has one command per controllable unit,
  none twice.
- The server (with its embedded worker) killed and started again on the same database:
  the steps that ended while it was down are recorded missed, then it decides again; the
  plant runs through the outage and delivers what it could not post.
- Duplicated and out-of-order telemetry decides exactly what clean telemetry decides.
- A silent PV meter: nothing released or spent for its steps, the status says so, an
  alarm is raised, and the fleet is still commanded.
- The plant killed and started again: units go stale, then fresh again.

The five scenarios run side by side (:class:`SideBySide`: the module takes as long as the
longest, not the sum); the last three share one server.

Timing never decides an outcome: every wait is a hang guard on what the API or the
database says; the kill in the middle of a step is made certain by holding the lock the
step's commit needs (the organisation's row, PostgreSQL) until the step's claim is seen.
"""

from __future__ import annotations

import signal
import threading
from collections import Counter
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy.orm import Session

from dashboard_support import ADMIN_EMAIL, ADMIN_PASSWORD
from dpflex.plant.runner import session_clock
from dpflex.storage import migrate
from dpflex.storage.database import Database
from dpflex.storage.releases import lock_organisation
from live_faults_support import Service, stored
from live_plant_support import (
    Plant,
    Scenario,
    SessionIds,
    SideBySide,
    all_commands,
    plant_then_session,
    steps_of,
    upload_inputs,
    wait_until,
    warm_up,
)
from service_support import (
    HAVE_SCALE_OUT,
    POSTGRES_ENV,
    REDIS_ENV,
    create_key,
    postgres_settings,
    sqlite_settings,
)

# one xdist worker runs the module (its scenarios start together)
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("live")]

STEP_MIN = 10
HALF_STEP_S = STEP_MIN * 60 / 2
SETTLED = ("decided", "missed")


MIGRATING = threading.Lock()
"""Alembic's migration context is one per process: scenarios side by side migrate in turn."""


def _started(settings: Any, folder: Path, **kw: Any) -> tuple[Service, str]:
    with MIGRATING:
        migrate.upgrade(settings)
    key = create_key(settings, email=ADMIN_EMAIL, password=ADMIN_PASSWORD)
    return Service(settings, key, folder, **kw), key


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Service]:
    folder = tmp_path_factory.mktemp("reliability")
    srv, _ = _started(sqlite_settings(folder), folder)
    srv.start()
    try:
        warm_up(srv, tmp_path_factory.mktemp("warm-up"))
        yield srv
    finally:
        srv.stop()


def _doc(server: Service, sid: int) -> dict[str, Any]:
    answer = server.client.get(f"/api/live/{sid}")
    assert answer.status_code == 200, answer.text
    body: dict[str, Any] = answer.json()
    return body


def _status(server: Service, sid: int) -> dict[str, Any]:
    answer = server.client.get(f"/api/live/{sid}/status")
    assert answer.status_code == 200, answer.text
    body: dict[str, Any] = answer.json()
    return body


def _check_commands(rows: list[dict[str, Any]], commands: list[dict[str, Any]]) -> None:
    """Each k once, settled; one command per controllable (fresh) unit of each decided
    step, none for a missed one; no command id twice."""
    ks = [r["k"] for r in rows]
    assert ks == list(range(len(rows))), ks
    ids = [c["command_id"] for c in commands]
    assert len(ids) == len(set(ids)), Counter(ids).most_common(3)
    pairs = [(c["k"], c["building_id"]) for c in commands]
    assert len(pairs) == len(set(pairs)), Counter(pairs).most_common(3)
    per_k = Counter(c["k"] for c in commands)
    for r in rows:
        want = r["units_fresh"] if r["status"] == "decided" else 0
        assert per_k.get(r["k"], 0) == want, (r, per_k)


def _stop(server: Service, sid: int) -> None:
    server.client.patch(f"/api/live/{sid}", json={"stop": True})


# --- 1. a worker killed in the middle of a step -----------------------------------------


def _takeover(_: Service, tmp_path: Path, __: SessionIds) -> dict[str, Any] | None:
    if not HAVE_SCALE_OUT:  # its test is skipped
        return None
    lease_s, steps, n = 4.0, 5, 6
    with postgres_settings(tmp_path, embedded_worker=False, lease_s=lease_s) as settings:
        api, key = _started(settings, tmp_path)
        api.start()
        workers = [Service(settings, key, tmp_path, worker=True, name=f"worker-{i}").start()
                   for i in range(2)]
        db = Database.from_settings(settings)
        plant = None
        try:
            inputs = upload_inputs(api, tmp_path, n=n, name="takeover")
            # the cut-off 1 min after t_k (1.5 s wall): the lease expires well before the
            # step ends (15 s wall), so the step itself is taken over
            plant, session = plant_then_session(
                api, inputs, tmp_path, steps=steps, clock={"speed": 40},
                cutoff_offset_s=60)
            sid = session["id"]
            first = wait_until("a decided step", lambda: [
                r for r in steps_of(api, sid) if r["status"] == "decided"])
            k = first[-1]["k"] + 1
            # hold the organisation's row: the step's commit waits on it, after its claim
            org_id = stored(settings, "SELECT organisation_id FROM live_sessions WHERE id = :s",
                            s=sid)[0]["organisation_id"]
            lock = Session(db.engine)
            lock_organisation(session=lock, organisation_id=org_id)
            try:
                claim = wait_until(f"step {k} claimed", lambda: stored(
                    settings, "SELECT lease_owner FROM live_steps WHERE session_id = :s AND "
                    "k = :k AND status = 'deciding'", s=sid, k=k), timeout_s=120)
                owner = str(claim[0]["lease_owner"])
                victim = next(w for w in workers if f":{w.pid}:" in owner)
                victim.kill()
            finally:
                lock.rollback()
                lock.close()
            # a worker whose commit is held up past its lease until another took the step
            # over (a long pause, a stalled database) writes nothing
            workers.append(Service(settings, key, tmp_path, worker=True,
                                   name="worker-2").start())
            wait_until(f"step {k} settled", lambda: stored(
                settings, "SELECT k FROM live_steps WHERE session_id = :s AND k = :k AND "
                "status != 'deciding'", s=sid, k=k), timeout_s=120)
            late_k = k + 1
            lock = Session(db.engine)
            lock_organisation(session=lock, organisation_id=org_id)
            try:
                claim = wait_until(f"step {late_k} claimed", lambda: stored(
                    settings, "SELECT lease_owner FROM live_steps WHERE session_id = :s AND "
                    "k = :k AND status = 'deciding'", s=sid, k=late_k), timeout_s=120)
                late_owner = str(claim[0]["lease_owner"])
                wait_until(f"step {late_k} taken over", lambda: stored(
                    settings, "SELECT k FROM live_steps WHERE session_id = :s AND k = :k AND "
                    "(status != 'deciding' OR lease_owner != :o)", s=sid, k=late_k,
                    o=late_owner), timeout_s=120)
            finally:
                lock.rollback()
                lock.close()
            late = next(w for w in workers if f":{w.pid}:" in late_owner)
            wait_until("the session's last step", lambda: _doc(api, sid)["status"] == "stopped",
                       timeout_s=300)
            assert plant.wait(timeout_s=120) == 0, plant.stderr()
            rows = stored(settings, "SELECT k, status, attempts, worker_id, units_fresh "
                          "FROM live_steps WHERE session_id = :s ORDER BY k", s=sid)
            commands = stored(settings, "SELECT command_id, k, building_id FROM live_commands "
                              "WHERE session_id = :s", s=sid)
        finally:
            if plant is not None:
                plant.close()
            db.dispose()
            for w in workers:
                w.stop()
            api.stop()
    return {"steps": steps, "k": k, "late_k": late_k, "rows": rows, "commands": commands,
            "victim_pid": victim.pid, "late_pid": late.pid, "late_log": late.log(),
            "sid": sid}


@pytest.mark.skipif(not HAVE_SCALE_OUT, reason=f"{POSTGRES_ENV} and {REDIS_ENV} not set")
def test_a_worker_killed_mid_step_is_taken_over_and_nothing_is_decided_twice(takeover_run):
    takeover = takeover_run.outcome()
    steps, k, late_k, rows, commands = (takeover[x] for x in (
        "steps", "k", "late_k", "rows", "commands"))
    victim_pid, late_pid, sid = takeover["victim_pid"], takeover["late_pid"], takeover["sid"]
    print(f"killed worker {victim_pid} holding step {k}, held worker {late_pid}'s commit "
          f"of step {late_k} past its lease; steps:",
          [(r["k"], r["status"], r["attempts"], str(r["worker_id"]).split(":")[1],
            r["units_fresh"])
           for r in rows], f"commands {len(commands)}")
    assert [r["status"] for r in rows] == ["decided"] * steps, rows
    taken = rows[k]
    # taken over by another worker process (the one running, or the one started since);
    # on a loaded machine the taker's own lease can run out too (a fresh worker's first
    # decision), so more than one take-over is allowed: decided once is what must hold
    # (_check_commands: one batch per decided step, no command id twice)
    assert taken["attempts"] >= 2 and f":{victim_pid}:" not in str(taken["worker_id"]), taken
    assert all(f":{victim_pid}:" not in str(r["worker_id"]) for r in rows[k:]), rows
    # the late worker's commit was refused: the step is the other's, decided once
    held = rows[late_k]
    assert held["attempts"] >= 2 and f":{late_pid}:" not in str(held["worker_id"]), held
    assert f"live session {sid} step {late_k}: lease lost" in takeover["late_log"], \
        takeover["late_log"]
    _check_commands(rows, commands)
    assert len(commands) == sum(r["units_fresh"] for r in rows) > 0


# --- 2. the server restarted ---------------------------------------------------------------


def _restart(_: Service, tmp_path: Path, __: SessionIds) -> dict[str, Any]:
    n = 4
    srv, _key = _started(sqlite_settings(tmp_path), tmp_path)
    srv.start()
    plant = None
    try:
        warm_up(srv, tmp_path / "warm-up")
        inputs = upload_inputs(srv, tmp_path, n=n, name="restart")
        plant, session = plant_then_session(srv, inputs, tmp_path, steps=40,
                                            clock={"speed": 30}, cutoff_offset_s=HALF_STEP_S)
        sid = session["id"]
        wait_until("a decided step", lambda: [
            r for r in steps_of(srv, sid) if r["status"] == "decided"])
        clock = session_clock(_doc(srv, sid), datetime.now(UTC))
        assert clock is not None
        srv.kill()
        down_at = datetime.now(UTC)
        k_down = clock.step_of(clock.now())
        # down until two whole steps after the one it was in have ended undecided
        wait_until("two steps ended", lambda: clock.now() >= clock.t(k_down + 2),
                   timeout_s=120)
        srv.start()
        up_at = datetime.now(UTC)
        wait_until("two steps decided after the restart", lambda: len([
            x for x in steps_of(srv, sid) if x["k"] > k_down + 1 and x["status"] == "decided"
        ]) >= 2, timeout_s=300)
        ran_through = plant.process.poll() is None
        _stop(srv, sid)
        code = plant.wait(timeout_s=120)
        rows = [r for r in steps_of(srv, sid) if r["status"] != "failed" or
                r["error"] != {"reason": "the session is stopped"}]
        commands = all_commands(srv, sid)
        alarms = _status(srv, sid)["alarms"]
    finally:
        if plant is not None:
            plant.close()
        srv.stop()
    return {"k_down": k_down, "down_s": (up_at - down_at).total_seconds(),
            "ran_through": ran_through, "code": code, "stderr": plant.stderr(),
            "rows": rows, "commands": commands, "alarms": alarms, "records": plant.records(),
            "log": plant.err_path.read_text(errors="replace")}


def test_a_server_restart_records_missed_steps_and_the_session_decides_again(restart_run):
    restart = restart_run.outcome()
    k_down, rows, commands, alarms, records = (restart[x] for x in (
        "k_down", "rows", "commands", "alarms", "records"))
    assert restart["ran_through"], restart["stderr"]  # it ran through the outage
    assert restart["code"] == 0, restart["stderr"]
    statuses = [r["status"] for r in rows]
    print(f"down {restart['down_s']:.1f} s wall from step {k_down}:",
          statuses, "plant end:", records[-1])
    missed = [r["k"] for r in rows if r["status"] == "missed"]
    assert {k_down + 1} <= set(missed), statuses  # ended while the server was down
    first_missed, last_missed = min(missed), max(missed)
    assert statuses[:first_missed] == ["decided"] * first_missed, statuses
    assert statuses[first_missed:last_missed + 1] == ["missed"] * (last_missed + 1 - first_missed)
    assert statuses[last_missed + 1:] and set(statuses[last_missed + 1:]) == {"decided"}
    assert {a["k"] for a in alarms if a["kind"] == "step_missed"} >= set(missed), alarms
    _check_commands(rows, commands)
    # the plant: a step record for every step through the outage, no post given up
    done = [r["step"] for r in records if "step" in r]
    assert set(range(k_down, last_missed + 2)) <= set(done), done
    log = restart["log"]
    assert "retrying with backoff" in log and "server back" in log, log[-2000:]
    sent = records[-1]["telemetry"]
    assert sent["retried"] > 0 and sent["unreachable"] == 0, sent
    assert sent["refused"] == 0 or "is stopped" in sent["last_error"], sent


# --- 3. duplicated and out-of-order telemetry ------------------------------------------


def _shuffled(server: Service, tmp_path: Path, ids: SessionIds) -> dict[str, Any]:
    steps, n = 3, 6
    inputs = upload_inputs(server, tmp_path, n=n, name="shuffled")
    common: dict[str, Any] = {"steps": steps, "clock": {"speed": 40},
                              "cutoff_offset_s": HALF_STEP_S, "ids": ids}
    for name in ("clean", "messy"):
        (tmp_path / name).mkdir()
    clean, a = plant_then_session(server, inputs, tmp_path / "clean", **common)
    try:
        messy, b = plant_then_session(server, inputs, tmp_path / "messy", "--duplicate-rate",
                                      "0.3", "--shuffle", "--seed", "3", **common)
    except BaseException:
        clean.close()
        raise
    try:
        assert clean.wait(timeout_s=300) == 0, clean.stderr()
        assert messy.wait(timeout_s=300) == 0, messy.stderr()
    finally:
        clean.close()
        messy.close()
    return {"steps": steps, "n": n, "rows_a": steps_of(server, a["id"]),
            "rows_b": steps_of(server, b["id"]), "cmd_a": all_commands(server, a["id"]),
            "cmd_b": all_commands(server, b["id"]), "end": messy.records()[-1]}


def test_duplicated_and_shuffled_telemetry_decides_what_clean_telemetry_decides(shuffled_run):
    shuffled = shuffled_run.outcome()
    steps, n, rows_a, rows_b, cmd_a, cmd_b, end = (shuffled[x] for x in (
        "steps", "n", "rows_a", "rows_b", "cmd_a", "cmd_b", "end"))
    print("messy telemetry:", end["telemetry"])
    sent = end["telemetry"]
    assert sent["duplicates"] > 0 and sent["unreachable"] == 0, end
    # refused: only what came after the session's last step (it takes no more telemetry)
    assert sent["refused"] == 0 or "is stopped" in sent["last_error"], end
    for rows in (rows_a, rows_b):
        assert [r["status"] for r in rows] == ["decided"] * steps, rows
        assert all(r["units_fresh"] == n for r in rows), rows
    decided_a = sorted((c["k"], c["building_id"], c["hvac_on"]) for c in cmd_a)
    decided_b = sorted((c["k"], c["building_id"], c["hvac_on"]) for c in cmd_b)
    assert decided_a == decided_b
    on = sum(c[2] for c in decided_a)
    assert 0 < on < len(decided_a), decided_a  # decisions that tell sessions apart
    keys = ("fleet_power_kw", "reference_kw", "reference_planned_kw", "meter_silent")
    assert [[r[x] for x in keys] for r in rows_a] == [[r[x] for x in keys] for r in rows_b]
    _check_commands(rows_b, cmd_b)


# --- 4. a silent PV meter -----------------------------------------------------------------


def _silent(server: Service, tmp_path: Path, ids: SessionIds) -> dict[str, Any]:
    steps, n, m = 4, 4, 1
    inputs = upload_inputs(server, tmp_path, n=n, name="silent")
    plant, session = plant_then_session(server, inputs, tmp_path, "--meter-silent-from",
                                        str(m), steps=steps, clock={"speed": 60},
                                        cutoff_offset_s=HALF_STEP_S, ids=ids)
    sid = session["id"]
    assert plant.wait(timeout_s=300) == 0, plant.stderr()
    spends = stored(server.settings, "SELECT instant_utc FROM privacy_spends WHERE "
                    "live_session_id = :s ORDER BY instant_utc", s=sid)
    return {"steps": steps, "n": n, "m": m, "inputs": inputs, "rows": steps_of(server, sid),
            "status": _status(server, sid), "commands": all_commands(server, sid),
            "spends": spends}


def test_a_silent_meter_releases_and_spends_nothing_and_the_fleet_is_still_commanded(silent_run):
    silent = silent_run.outcome()
    steps, n, m, inputs, rows, status, commands, spends = (silent[x] for x in (
        "steps", "n", "m", "inputs", "rows", "status", "commands", "spends"))
    print("meter silent per step:", [r["meter_silent"] for r in rows], "released:",
          [r["reference_kw"] for r in rows], "spends:", len(spends))
    assert [r["status"] for r in rows] == ["decided"] * steps, rows
    # the rows of t_0 .. t_{m-1} arrived; from step m + 1 on, the one before is missing
    assert [r["meter_silent"] for r in rows] == [False] * (m + 1) + [True] * (steps - m - 1)
    assert all(r["reference_kw"] is not None for r in rows[:m]), rows
    assert all(r["reference_kw"] is None for r in rows[m:]), rows
    start = datetime.fromisoformat(inputs.profile["start"])
    instants = [datetime.fromisoformat(str(s["instant_utc"])).replace(tzinfo=UTC)
                for s in spends]
    assert instants == [start + i * timedelta(minutes=STEP_MIN) for i in range(m)], instants
    assert status["meter_silent"] is True, status
    silent_ks = sorted(a["k"] for a in status["alarms"] if a["kind"] == "meter_silent")
    assert silent_ks == list(range(m + 1, steps)), status["alarms"]
    assert all(r["units_fresh"] == n for r in rows), rows  # still commanded, every step
    _check_commands(rows, commands)
    assert len(commands) == steps * n


# --- 5. the plant restarted --------------------------------------------------------------


def _replant(server: Service, tmp_path: Path, ids: SessionIds) -> dict[str, Any]:
    n = 4
    inputs = upload_inputs(server, tmp_path, n=n, name="replant")
    (tmp_path / "first").mkdir()
    first, session = plant_then_session(server, inputs, tmp_path / "first", steps=40,
                                        clock={"speed": 60}, cutoff_offset_s=HALF_STEP_S,
                                        stale_after_steps=1, offline_after_steps=4, ids=ids)
    sid = session["id"]
    second = None
    try:
        wait_until("a decided step", lambda: [
            r for r in steps_of(server, sid) if r["status"] == "decided"])
        first.terminate(signal.SIGKILL)
        first.process.wait(timeout=30)
        stale = wait_until("every unit stale", lambda: [
            r for r in steps_of(server, sid)
            if r["status"] == "decided" and r["units_stale"] == n], timeout_s=300)[0]["k"]
        (tmp_path / "second").mkdir()
        second = Plant(server, inputs, sid, tmp_path / "second")
        fresh = wait_until("every unit fresh again", lambda: [
            r for r in steps_of(server, sid)
            if r["k"] > stale and r["status"] == "decided" and r["units_fresh"] == n],
            timeout_s=300)[0]["k"]
        _stop(server, sid)
        code = second.wait(timeout_s=120)
    finally:
        first.close()
        if second is not None:
            second.close()
    return {"code": code, "stderr": second.stderr(), "records": second.records(),
            "rows": [r for r in steps_of(server, sid) if r["k"] <= fresh],
            "commands": [c for c in all_commands(server, sid) if c["k"] <= fresh]}


def test_a_restarted_plant_makes_stale_units_fresh_again(replant_run):
    replant = replant_run.outcome()
    rows = replant["rows"]
    assert replant["code"] == 0, replant["stderr"]
    print("fresh/stale/offline:", [(r["units_fresh"], r["units_stale"], r["units_offline"])
                                   for r in rows])
    assert [r["status"] for r in rows] == ["decided"] * len(rows), rows
    assert all(r["units_offline"] == 0 for r in rows), rows
    _check_commands(rows, replant["commands"])
    assert any("step" in r for r in replant["records"]), replant["records"]


# --- the scenarios, side by side -----------------------------------------------------------

SCENARIOS = {"takeover_run": _takeover, "restart_run": _restart, "shuffled_run": _shuffled,
             "silent_run": _silent, "replant_run": _replant}


@pytest.fixture(scope="module")
def side(request: pytest.FixtureRequest, server: Service,
         tmp_path_factory: pytest.TempPathFactory) -> Iterator[SideBySide]:
    started = SideBySide(request, SCENARIOS, tmp_path_factory, server)
    try:
        yield started
    finally:
        started.close()


@pytest.fixture
def takeover_run(side: SideBySide) -> Scenario:
    return side.scenario("takeover_run")


@pytest.fixture
def restart_run(side: SideBySide) -> Scenario:
    return side.scenario("restart_run")


@pytest.fixture
def shuffled_run(side: SideBySide) -> Scenario:
    return side.scenario("shuffled_run")


@pytest.fixture
def silent_run(side: SideBySide) -> Scenario:
    return side.scenario("silent_run")


@pytest.fixture
def replant_run(side: SideBySide) -> Scenario:
    return side.scenario("replant_run")
