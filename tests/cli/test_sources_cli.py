"""`dpflex sources create|list|set`: declares PV sources the API then shows, changes a
sensitivity (audited), and bad input (not a number, out of range, a half location, an
unknown organisation or source, a name taken) exits 2 naming the option and changes
nothing."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from dpflex.storage import audit as audit_repo
from dpflex.storage import migrate
from dpflex.storage.database import Database
from service_support import create_key, settings_env, sqlite_settings


@pytest.fixture
def env(tmp_path):
    settings = sqlite_settings(tmp_path)
    migrate.upgrade(settings)
    create_key(settings)  # creates Local, its default source and its admin
    return settings, settings_env(settings)


def _dpflex(environ, *args):
    return subprocess.run([sys.executable, "-m", "dpflex.cli", *args], env=environ,
                          capture_output=True, text=True, timeout=120)


def _sources(environ):
    out = _dpflex(environ, "sources", "list", "--org", "Local")
    assert out.returncode == 0, out.stderr
    return {s["name"]: s for s in map(json.loads, out.stdout.splitlines())}


def _audited(settings):
    db = Database.from_settings(settings)
    try:
        with db.read() as s:
            return [e.action for e in audit_repo.list_entries(
                session=s, organisation_id=1, limit=50, offset=0)
                if e.action.startswith("pv_source")]
    finally:
        db.dispose()


def test_sources_are_created_listed_and_set_and_bad_input_exits_2(env):
    settings, environ = env
    assert _sources(environ)["Default"]["sensitivity_kw"] is None
    made = _dpflex(environ, "sources", "create", "--org", "Local", "--name", "Roof A",
                   "--sensitivity-kw", "4.5", "--location", "39.74,-105.18")
    assert made.returncode == 0, made.stderr
    assert "Roof A" in made.stdout and "4.5 kW" in made.stdout
    listed = _sources(environ)["Roof A"]
    assert (listed["sensitivity_kw"], listed["latitude"], listed["longitude"]) == (
        4.5, 39.74, -105.18)
    raised = _dpflex(environ, "sources", "set", "--org", "Local", "--name", "Roof A",
                     "--sensitivity-kw", "6")
    assert raised.returncode == 0, raised.stderr
    assert _sources(environ)["Roof A"]["sensitivity_kw"] == 6.0
    assert _audited(settings) == ["pv_source_changed", "pv_source_created"]
    for args, option in (
        (("create", "--name", "B", "--sensitivity-kw", "abc"), "--sensitivity-kw"),
        (("create", "--name", "B", "--sensitivity-kw", "0"), "--sensitivity-kw"),
        (("create", "--name", "B", "--sensitivity-kw", "nan"), "--sensitivity-kw"),
        (("create", "--name", "B", "--sensitivity-kw", "1", "--location", "91,0"),
         "--location"),
        (("create", "--name", "B", "--sensitivity-kw", "1", "--location", "10"), "--location"),
        (("create", "--name", "Roof A", "--sensitivity-kw", "1"), "--name"),
        (("set", "--name", "Nowhere", "--sensitivity-kw", "1"), "--name"),
        (("set", "--name", "Roof A", "--sensitivity-kw", "-2"), "--sensitivity-kw"),
        (("set", "--name", "Roof A"), "--sensitivity-kw"),
    ):
        r = _dpflex(environ, "sources", args[0], "--org", "Local", *args[1:])
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert option in r.stderr, (args, r.stderr)
    unknown = _dpflex(environ, "sources", "list", "--org", "Nobody")
    assert unknown.returncode == 2 and "--org" in unknown.stderr
    assert set(_sources(environ)) == {"Default", "Roof A"}
    assert _sources(environ)["Roof A"]["sensitivity_kw"] == 6.0
    assert len(_audited(settings)) == 2  # nothing stored on bad input
