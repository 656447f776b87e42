"""`dpflex migrate`, `dpflex load-demo` and `dpflex orgs set-budget` on a fresh database:
they store the demo of Local once and set its budget, and run without importing
dpflex.api (only `dpflex serve` builds the app; `users` and `keys` still use
dpflex.services.accounts)."""

from __future__ import annotations

import json
import subprocess
import sys

from service_support import settings_env, sqlite_settings

COMMANDS = (["migrate"], ["load-demo"], ["load-demo"],
            ["orgs", "set-budget", "--org", "Local", "--epsilon-per-day", "28.8"])

SCRIPT = """
import json, sys
from dpflex.cli import main
for args in json.loads(sys.argv[1]):
    code = main(args)
    api = sorted(m for m in sys.modules if m == "dpflex.api" or m.startswith("dpflex.api."))
    print(json.dumps({"command": args, "code": code, "api": api}), flush=True)
"""


def test_migrate_load_demo_and_set_budget_run_without_importing_the_api(tmp_path):
    env = settings_env(sqlite_settings(tmp_path))
    done = subprocess.run([sys.executable, "-c", SCRIPT, json.dumps(COMMANDS)], env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    lines = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    ran = [line for line in lines if "command" in line]
    assert [(r["command"], r["code"], r["api"]) for r in ran] == [
        (c, 0, []) for c in COMMANDS], done.stderr
    first, again = (line for line in lines if "created" in line)
    assert first["created"] is True and again["created"] is False
    assert (again["fleet_id"], again["profile_id"]) == (first["fleet_id"], first["profile_id"])
    assert first["privacy"]["mechanism"] == "laplace"
    assert "privacy budget of Local: epsilon 28.8 per 24-hour window" in done.stdout
