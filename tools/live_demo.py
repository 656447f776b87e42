"""``make live-demo``: a live session on the demo fleet, driven by ``dpflex plant``.

Run it while ``make run`` serves (a second terminal): it makes an API key for the admin of
``Local`` (``dpflex keys create``, on the same ``./data`` database), downloads the demo
fleet and profile from the server, creates a live session in dispatch mode on a simulated
clock (default 60 times the wall clock: a day in 24 minutes) starting at the profile's
first step, prints the session's dashboard page, and runs ``dpflex plant`` on the same
fleet and profile until the session ends or Ctrl-C. Usage:
``python tools/live_demo.py [--url URL] [--speed 60] [--steps 144]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

DEMO_FLEET_NAME = "demo fleet"
DEMO_PROFILE_NAME = "demo profile"


def _dpflex() -> list[str]:
    script = Path(sys.executable).with_name("dpflex")
    return [str(script)] if script.exists() else [sys.executable, "-m", "dpflex.cli"]


class Api:
    def __init__(self, url: str, key: str) -> None:
        self.url = url.rstrip("/")
        self.key = key

    def call(self, method: str, path: str, body: Any = None) -> Any:
        data = None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(self.url + path, data=data, method=method)
        request.add_header("Authorization", f"Bearer {self.key}")
        if data is not None:
            request.add_header("Content-Type", "application/json")
        try:
            with urllib.request.urlopen(request, timeout=60) as answer:
                raw = answer.read()
                kind = answer.headers.get("content-type", "")
        except urllib.error.HTTPError as err:
            raise SystemExit(f"live-demo: {method} {path}: HTTP {err.code}: "
                             f"{err.read().decode(errors='replace')[:500]}") from err
        except urllib.error.URLError as err:
            raise SystemExit(f"live-demo: no server at {self.url} ({err.reason}): start it "
                             "with `make run` first") from err
        return json.loads(raw) if "json" in kind else raw


def make_key(email: str) -> str:
    """A new operate-scope key of ``email`` (on the database of DPFLEX_* / ./data)."""
    done = subprocess.run([*_dpflex(), "keys", "create", "--email", email, "--scope", "operate"],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"live-demo: dpflex keys create failed: {done.stderr.strip()}")
    return done.stdout.strip().splitlines()[-1]


def _dpflex_run(*argv: str) -> None:
    done = subprocess.run([*_dpflex(), *argv], capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"live-demo: dpflex {' '.join(argv)} failed: {done.stderr.strip()}")


def _ready_to_release(api: Api, source_id: int, budget_epsilon_per_day: float) -> None:
    """A session releases only within the organisation's budget and with its source's ΔQ
    (docs/privacy.md): set them where the demo database has none."""
    budget = api.call("GET", "/api/organisation/privacy-budget")
    if not budget["set"]:
        _dpflex_run("orgs", "set-budget", "--org", budget["organisation"],
                    "--epsilon-per-day", repr(budget_epsilon_per_day), "--delta", "1e-5")
    source = next(s for s in api.call("GET", "/api/pv-sources") if s["id"] == source_id)
    if source["sensitivity_kw"] is None:
        from dpflex.scenarios.demo import DEMO_PV_PEAK_PER_BUILDING_KW

        _dpflex_run("sources", "set", "--org", budget["organisation"], "--name",
                    source["name"], "--sensitivity-kw", repr(DEMO_PV_PEAK_PER_BUILDING_KW))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="live_demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--url", default=os.environ.get("DPFLEX_URL", "http://127.0.0.1:8000"))
    p.add_argument("--email", default="admin@localhost", help="whose API key is made")
    p.add_argument("--speed", type=float, default=60.0)
    p.add_argument("--steps", type=int, default=144, help="session length (default a day)")
    p.add_argument("--epsilon-per-day", type=float, default=5.0)
    p.add_argument("--delta", type=float, default=1e-5)
    p.add_argument("--budget-epsilon-per-day", type=float, default=50.0,
                   help="the organisation's daily budget, set only where it has none")
    p.add_argument("--folder", type=Path, default=Path("data") / "live-demo")
    args = p.parse_args(argv)
    key = os.environ.get("DPFLEX_KEY") or make_key(args.email)
    api = Api(args.url, key)
    fleets = [f for f in api.call("GET", "/api/fleets") if f["name"] == DEMO_FLEET_NAME]
    profiles = [f for f in api.call("GET", "/api/profiles") if f["name"] == DEMO_PROFILE_NAME]
    if not fleets or not profiles:
        raise SystemExit("live-demo: no demo fleet or profile on the server: `make run` "
                         "loads them (dpflex load-demo)")
    fleet, profile = fleets[0], profiles[0]
    _ready_to_release(api, profile["pv_source_id"], args.budget_epsilon_per_day)
    args.folder.mkdir(parents=True, exist_ok=True)
    fleet_csv = args.folder / "fleet.csv"
    profile_csv = args.folder / "profile.csv"
    fleet_csv.write_bytes(api.call("GET", f"/api/fleets/{fleet['id']}/buildings.csv"))
    profile_csv.write_bytes(api.call("GET", f"/api/profiles/{profile['id']}.csv"))
    session = api.call("POST", "/api/live", {
        "fleet_id": fleet["id"], "pv_source_id": profile["pv_source_id"], "mode": "dispatch",
        "privacy": {"epsilon_per_day": args.epsilon_per_day, "delta": args.delta},
        "step_minutes": round(profile["step_minutes"]), "start_at": profile["start"],
        "steps": args.steps, "clock": {"speed": args.speed},
        # the cut-off half a step after each boundary: time for the plant's readings
        "cutoff_offset_s": round(profile["step_minutes"]) * 30,
        "control": {"forecast": "clearsky-persistence"},
    })
    print(f"live-demo: session {session['id']} on {fleet['name']} at {args.speed:g}x: "
          f"{args.url.rstrip('/')}/live/{session['id']}", file=sys.stderr, flush=True)
    env = {**os.environ, "DPFLEX_PLANT_KEY": key}
    plant = [*_dpflex(), "plant", "--url", args.url, "--session", str(session["id"]),
             "--fleet", str(fleet_csv), "--profile", str(profile_csv),
             "--speed", f"{args.speed:g}"]
    try:
        return subprocess.run(plant, env=env).returncode
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
