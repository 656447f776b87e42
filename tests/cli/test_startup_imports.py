"""The commands that do not compute start without the numerical stack: ``dpflex --help``
and the account commands import neither OpenDP (which pulls in scikit-learn), SCIP,
cvxpy nor numpy; ``simulate --help`` does (its choices come from the core), which shows
the check sees those imports. The account commands check that the database is at the
latest migration without Alembic (``dpflex migrate`` does import it). Each command runs
in a fresh interpreter, and the modules it loaded are read from ``sys.modules`` when it
returns."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from dpflex.storage import migrate
from service_support import settings_env, sqlite_settings

HEAVY = ("opendp", "sklearn", "pyscipopt", "cvxpy", "numpy", "scipy", "pandas")

_PROBE = """
import contextlib, io, json, sys
from dpflex.cli import main
out = io.StringIO()
with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
    try:
        code = main(sys.argv[1:])
    except SystemExit as stop:
        code = stop.code
loaded = sorted({m.split('.')[0] for m in sys.modules} & set(json.loads(%r)))
print(json.dumps({"code": code, "loaded": loaded, "output": out.getvalue()}))
"""


def _loaded(*argv: str, env: dict[str, str] | None = None, stdin: str = "",
            watch: tuple[str, ...] = HEAVY) -> dict[str, object]:
    probe = _PROBE % json.dumps(watch)
    done = subprocess.run([sys.executable, "-c", probe, *argv], capture_output=True, text=True,
                          timeout=300, env=env, input=stdin)
    assert done.returncode == 0, done.stderr
    result: dict[str, object] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


@pytest.mark.parametrize("argv", [["--help"], ["users", "--help"], ["keys", "create", "--help"],
                                  ["plant", "--help"], ["live", "--help"],
                                  ["live", "create", "--help"]])
def test_help_imports_no_numerical_library(argv):
    result = _loaded(*argv)
    assert result["code"] == 0 and "usage: dpflex" in str(result["output"])
    assert result["loaded"] == [], result["loaded"]


def test_simulate_help_does_import_the_core():
    """The probe sees a heavy import when there is one: the simulate options' choices
    come from the core (controllers, forecasters), which imports numpy and SCIP."""
    result = _loaded("simulate", "--help")
    assert result["code"] == 0 and "--controller" in str(result["output"])
    assert {"numpy", "pyscipopt"} <= set(result["loaded"]), result["loaded"]


def test_users_and_keys_create_import_no_numerical_library(tmp_path):
    settings = sqlite_settings(tmp_path)
    migrate.upgrade(settings)
    env = settings_env(settings)
    made = _loaded("users", "create", "--org", "Acme", "--email", "ops@acme.example",
                   "--role", "operator", "--password-stdin", env=env,
                   stdin="a long enough password\n")
    assert made["code"] == 0 and "created" in str(made["output"]), made
    assert made["loaded"] == [], made["loaded"]
    key = _loaded("keys", "create", "--email", "ops@acme.example", "--scope", "read", env=env)
    assert key["code"] == 0 and "dpf_" in str(key["output"]), key
    assert key["loaded"] == [], key["loaded"]


def test_the_privacy_core_loads_opendp_without_its_scikit_learn_extras():
    """The core takes OpenDP's measurements and combinators from their own modules
    (dpflex.core.opendp_api), not from opendp.prelude, which imports scikit-learn."""
    code = ("import sys, json, dpflex.core.privacy, dpflex.core.ledger; "
            "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, check=True)
    loaded = set(json.loads(done.stdout))
    assert "opendp" in loaded and "sklearn" not in loaded, sorted(loaded)


def test_the_account_commands_check_the_schema_without_alembic(tmp_path):
    settings = sqlite_settings(tmp_path)
    env = settings_env(settings)
    migrated = _loaded("migrate", env=env, watch=("alembic",))
    assert migrated["code"] == 0 and migrated["loaded"] == ["alembic"], migrated
    made = _loaded("users", "create", "--org", "Acme", "--email", "ops@acme.example",
                   "--role", "operator", env=env, watch=("alembic",))
    assert made["code"] == 0 and "created" in str(made["output"]), made
    assert made["loaded"] == [], made["loaded"]
    key = _loaded("keys", "create", "--email", "ops@acme.example", "--scope", "read", env=env,
                  watch=("alembic",))
    assert key["code"] == 0 and key["loaded"] == [], key
    # the check itself still refuses a database behind the code
    migrate.downgrade(settings, "0007")
    behind = _loaded("users", "create", "--org", "Acme", "--email", "two@acme.example",
                     "--role", "viewer", env=env, watch=("alembic",))
    assert behind["code"] != 0 and "dpflex migrate" in str(behind["output"]), behind
    assert behind["loaded"] == [], behind["loaded"]
