"""``dpflex live``: the live-session commands as a client of a real server (uvicorn in
this process): each prints the API's JSON; a refused request exits 2 with the server's
error (naming the field, or the row and column of a CSV file); an unreachable server exits
1; --url and --key default to DPFLEX_URL and DPFLEX_KEY."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import httpx
import pytest

from dpflex.cli import main
from live_api_support import (
    CUTOFF_OFFSET_S,
    N_BUILDINGS,
    START,
    database,
    decide_step,
    make_world,
    t,
)
from service_support import InProcessUvicorn, bearer, create_key, free_port, migrated_settings


@pytest.fixture
def server(tmp_path: Path) -> Iterator[dict[str, Any]]:
    with migrated_settings("sqlite", tmp_path, embedded_worker=False) as s:
        key = create_key(s)
        with InProcessUvicorn(s) as srv, httpx.Client(base_url=srv.url, timeout=60,
                                                      headers=bearer(key)) as c:
            yield {"settings": s, "url": srv.url, "key": key, "world": make_world(c)}


def _live(server: dict[str, Any], capsys: pytest.CaptureFixture[str], *argv: str
          ) -> tuple[int, Any, str]:
    """Run ``dpflex live --url U --key K ARGV``: (exit code, its JSON out, its stderr)."""
    code = main(["live", "--url", server["url"], "--key", server["key"], *argv])
    out, err = capsys.readouterr()
    return code, json.loads(out) if out.strip() else None, err


def _create_args(server: dict[str, Any], *extra: str) -> list[str]:
    world = server["world"]
    return ["create", "--fleet-id", str(world["fleet_id"]),
            "--pv-source-id", str(world["pv_source_id"]), "--epsilon-per-day", "50",
            "--delta", "1e-6", "--seed", "11", "--start-at", START, "--steps", "6",
            "--speed", "1", "--mode", "dispatch", "--cutoff-offset-s", str(CUTOFF_OFFSET_S),
            "--control", '{"controller": "greedy", "forecast": "persistence", '
                         '"horizon_steps": 3}', *extra]


def test_a_session_from_creation_to_deletion(server, capsys, tmp_path):
    code, made, _ = _live(server, capsys, *_create_args(server))
    assert code == 0 and made["status"] == "running" and made["mode"] == "dispatch"
    assert made["start_at"] == t(0) and made["steps"] == 6 and made["speed"] == 1.0
    assert made["control"]["horizon_steps"] == 3 and made["seeded"] is True
    assert made["cutoff_offset_s"] == CUTOFF_OFFSET_S
    sid = str(made["id"])
    assert _live(server, capsys, "list")[1][0]["id"] == made["id"]
    assert _live(server, capsys, "show", sid)[1]["n_buildings"] == N_BUILDINGS
    assert _live(server, capsys, "show", sid, "--status")[1]["next_step"] == 0
    # telemetry from a building CSV file and a JSON file
    buildings = server["world"]["building_ids"]
    csv_file = tmp_path / "buildings.csv"
    csv_file.write_text("valid_at,building_id,temp_indoor_c,hvac_on\n"
                        + "".join(f"{t(0)},{b},23.0,0\n" for b in buildings))
    code, ingested, _ = _live(server, capsys, "telemetry", sid, str(csv_file))
    assert code == 0 and ingested == {"accepted": N_BUILDINGS, "duplicates": 0, "late": 0}
    json_file = tmp_path / "meter.json"
    json_file.write_text(json.dumps({"meter": [{"valid_at": t(0), "pv_kw": 5.0,
                                                "temp_outdoor_c": 30.0, "ghi_w_m2": 600.0}]}))
    assert _live(server, capsys, "telemetry", sid, str(json_file))[1]["accepted"] == 1
    db = database(server["settings"])
    try:
        assert decide_step(db, made["id"], 0) == [(made["id"], 0)]
    finally:
        db.dispose()
    code, page, _ = _live(server, capsys, "commands", sid, "--since", "0", "--limit", "3")
    assert code == 0 and len(page["commands"]) == 3
    code, rest, _ = _live(server, capsys, "commands", sid, "--since", str(page["next_since"]))
    assert len(rest["commands"]) == N_BUILDINGS - 3
    assert {c["building_id"] for c in page["commands"] + rest["commands"]} == set(buildings)
    steps = _live(server, capsys, "show", sid, "--steps")[1]
    assert [(s["k"], s["status"]) for s in steps] == [(0, "decided")]
    assert _live(server, capsys, "mode", sid, "shadow")[1]["mode"] == "shadow"
    assert _live(server, capsys, "stop", sid)[1]["status"] == "stopped"
    code, again, err = _live(server, capsys, "mode", sid, "dispatch")
    assert code == 2 and again is None and "HTTP 409 ConflictError" in err
    assert _live(server, capsys, "delete", sid)[:2] == (0, {"deleted": made["id"]})
    code, _, err = _live(server, capsys, "show", sid)
    assert code == 2 and "HTTP 404 NotFoundError" in err


def test_refusals_exit_2_naming_what_is_wrong(server, capsys, tmp_path):
    code, _, err = _live(server, capsys, *_create_args(server, "--step-minutes", "7"))
    assert code == 2 and "HTTP 422 InvalidParameterError (field step_minutes)" in err
    code, _, err = _live(server, capsys, *_create_args(server, "--control", "{nope"))
    assert code == 2 and "--control: not JSON" in err
    sid = str(_live(server, capsys, *_create_args(server))[1]["id"])
    bad = tmp_path / "bad.csv"
    bad.write_text(f"valid_at,building_id,temp_indoor_c,hvac_on\n{t(0)},nobody,23.0,0\n")
    code, _, err = _live(server, capsys, "telemetry", sid, str(bad))
    assert code == 2 and "(file request body (CSV), row 1, column building_id)" in err, err
    code, _, err = _live(server, capsys, "telemetry", sid, str(tmp_path / "missing.json"))
    assert code == 2 and "cannot read" in err
    code, _, err = _live(server, capsys, "telemetry", sid, "-")
    assert code == 2 and "needs --format" in err
    with pytest.raises(SystemExit) as stop:  # argparse: a bad option value
        main(["live", "commands", sid, "--since", "x"])
    assert stop.value.code == 2
    code = main(["live", "--url", server["url"], "--key", "dpf_not-a-key", "list"])
    assert code == 2 and "HTTP 401" in capsys.readouterr().err
    code = main(["live", "--url", f"http://127.0.0.1:{free_port()}", "list"])
    assert code == 1 and "cannot reach" in capsys.readouterr().err


def test_url_and_key_come_from_the_environment(server, capsys, monkeypatch):
    monkeypatch.setenv("DPFLEX_URL", server["url"])
    monkeypatch.setenv("DPFLEX_KEY", server["key"])
    assert main(["live", "list"]) == 0
    assert json.loads(capsys.readouterr().out) == []
    # the options win over the environment, before or after the command
    monkeypatch.setenv("DPFLEX_KEY", "dpf_not-a-key")
    assert main(["live", "list", "--key", server["key"]]) == 0
    capsys.readouterr()
    env = {**os.environ, "DPFLEX_KEY": server["key"]}
    done = subprocess.run([sys.executable, "-m", "dpflex.cli", "live", "list"], env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and json.loads(done.stdout) == [], done.stderr


def test_start_starts_a_scheduled_session_once(server, capsys):
    args = _create_args(server)
    at = args.index("--speed")
    del args[at:at + 2]  # the wall clock, t_0 tomorrow: scheduled
    tomorrow = datetime.now(UTC).replace(minute=0, second=0, microsecond=0) + timedelta(days=1)
    args[args.index("--start-at") + 1] = tomorrow.isoformat()
    code, made, _ = _live(server, capsys, *args)
    assert code == 0 and made["status"] == "scheduled", made
    code, started, _ = _live(server, capsys, "start", str(made["id"]))
    assert code == 0 and started["start_at"] < made["start_at"], started
    assert _live(server, capsys, "show", str(made["id"]))[1]["start_at"] == started["start_at"]
    running = _live(server, capsys, *_create_args(server))[1]  # a simulated clock
    code, again, err = _live(server, capsys, "start", str(running["id"]))
    assert code == 2 and again is None and "HTTP 409 ConflictError" in err, err
    assert "a simulated clock starts when its session is created" in err
