"""`dpflex orgs set-budget`: sets the budget the API then enforces, 'none' unsets it, and
bad input (not a number, <= 0, nan, inf, unknown organisation, bad delta) exits 2 and
changes nothing."""

from __future__ import annotations

import subprocess
import sys

import pytest

from dpflex.storage import accounts as account_repo
from dpflex.storage import audit as audit_repo
from dpflex.storage import migrate
from dpflex.storage.database import Database
from service_support import create_key, settings_env, sqlite_settings


@pytest.fixture
def env(tmp_path):
    settings = sqlite_settings(tmp_path)
    migrate.upgrade(settings)
    create_key(settings)  # creates Local and its admin
    return settings, settings_env(settings)


def _dpflex(environ, *args):
    return subprocess.run(
        [sys.executable, "-m", "dpflex.cli", *args],
        env=environ,
        capture_output=True,
        text=True,
        timeout=120,
    )


def _budget(settings):
    db = Database.from_settings(settings)
    try:
        with db.read() as s:
            org = account_repo.get_organisation_by_name(session=s, name="Local")
            assert org is not None
            entries = audit_repo.list_entries(
                session=s, organisation_id=org.id, limit=50, offset=0, action="budget_changed"
            )
            return org.privacy_budget_epsilon_per_day, org.privacy_delta, len(entries)
    finally:
        db.dispose()


def test_set_budget_sets_unsets_and_refuses_bad_input_with_exit_2(env):
    settings, environ = env
    ok = _dpflex(environ, "orgs", "set-budget", "--org", "Local", "--epsilon-per-day", "28.8")
    assert ok.returncode == 0, ok.stderr
    assert "28.8 per 24-hour window" in ok.stdout
    assert _budget(settings) == (28.8, 1e-6, 1)
    for bad in (
        ["--epsilon-per-day", "abc"],
        ["--epsilon-per-day", "-1"],
        ["--epsilon-per-day", "0"],
        ["--epsilon-per-day", "nan"],
        ["--epsilon-per-day", "inf"],
        ["--epsilon-per-day", "5", "--delta", "1"],
        ["--epsilon-per-day", "5", "--delta", "x"],
    ):
        r = _dpflex(environ, "orgs", "set-budget", "--org", "Local", *bad)
        assert r.returncode == 2, (bad, r.stdout, r.stderr)
        assert "error" in r.stderr
    unknown = _dpflex(environ, "orgs", "set-budget", "--org", "Nobody", "--epsilon-per-day", "1")
    assert unknown.returncode == 2 and "Nobody" in unknown.stderr
    missing = _dpflex(environ, "orgs", "set-budget", "--org", "Local")
    assert missing.returncode == 2
    assert _budget(settings) == (28.8, 1e-6, 1)  # nothing changed
    delta = _dpflex(
        environ,
        "orgs",
        "set-budget",
        "--org",
        "Local",
        "--epsilon-per-day",
        "10",
        "--delta",
        "1e-8",
    )
    assert delta.returncode == 0 and _budget(settings) == (10.0, 1e-8, 2)
    unset = _dpflex(environ, "orgs", "set-budget", "--org", "Local", "--epsilon-per-day", "none")
    assert unset.returncode == 0 and "nothing can be released" in unset.stdout
    assert _budget(settings) == (None, 1e-8, 3)
