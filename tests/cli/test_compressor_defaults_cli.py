"""`dpflex orgs set-compressor-defaults`: sets the organisation's defaults that runs then
use, keeps what is not given, 'none' unsets; bad input exits 2 and changes nothing; the
change is audited."""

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
    return subprocess.run([sys.executable, "-m", "dpflex.cli", "orgs",
                           "set-compressor-defaults", *args],
                          env=environ, capture_output=True, text=True, timeout=120)


def _stored(settings):
    db = Database.from_settings(settings)
    try:
        with db.read() as s:
            org = account_repo.get_organisation_by_name(session=s, name="Local")
            assert org is not None
            entries = audit_repo.list_entries(session=s, organisation_id=org.id, limit=50,
                                              offset=0, action="compressor_defaults_changed")
            return (org.compressor_min_on_minutes, org.compressor_min_off_minutes,
                    org.compressor_max_starts_per_hour, len(entries))
    finally:
        db.dispose()


def test_sets_keeps_unsets_and_refuses_bad_input_with_exit_2(env):
    settings, environ = env
    ok = _dpflex(environ, "--org", "Local", "--min-on-minutes", "20", "--min-off-minutes", "15")
    assert ok.returncode == 0, ok.stderr
    assert "minimum on 20 min, minimum off 15 min, maximum starts none" in ok.stdout
    assert _stored(settings) == (20.0, 15.0, None, 1)
    kept = _dpflex(environ, "--org", "Local", "--max-starts-per-hour", "4")
    assert kept.returncode == 0 and _stored(settings) == (20.0, 15.0, 4.0, 2)
    for bad in (["--min-on-minutes", "abc"], ["--min-on-minutes", "-1"],
                ["--min-off-minutes", "241"], ["--min-off-minutes", "nan"],
                ["--max-starts-per-hour", "0"], ["--max-starts-per-hour", "inf"], []):
        r = _dpflex(environ, "--org", "Local", *bad)
        assert r.returncode == 2, (bad, r.stdout, r.stderr)
        assert "error" in r.stderr
    unknown = _dpflex(environ, "--org", "Nobody", "--min-on-minutes", "1")
    assert unknown.returncode == 2 and "Nobody" in unknown.stderr
    assert _stored(settings) == (20.0, 15.0, 4.0, 2)  # nothing changed
    unset = _dpflex(environ, "--org", "Local", "--min-on-minutes", "none")
    assert unset.returncode == 0 and _stored(settings) == (None, 15.0, 4.0, 3)
