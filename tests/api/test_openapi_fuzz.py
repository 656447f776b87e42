"""Schemathesis against the OpenAPI schema, in-process over ASGI: bounded, derandomized
examples of every operation, and no response is a server error (5xx).

The app (no worker) runs on a migrated temporary SQLite database that already holds a
fleet, a profile and a succeeded run of ``Local``, so ids 1 lead somewhere real; every
request is authenticated with an API key of an admin of ``Local``.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from pathlib import Path

import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error

from dpflex.api.app import create_app
from dpflex.core.controllers import ControlSpec
from dpflex.storage import fleets as fleet_repo
from dpflex.storage import migrate
from dpflex.storage import profiles as profile_repo
from dpflex.storage import runs as run_repo
from dpflex.storage.accounts import local_organisation_id as local_org
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.worker.queue import RunQueue
from dpflex.worker.runner import RunWorker
from service_support import bearer, create_key, small_fleet, small_profile, sqlite_settings


def _app():
    folder = Path(tempfile.mkdtemp(prefix="dpflex-fuzz-"))
    atexit.register(shutil.rmtree, folder, True)
    cfg = sqlite_settings(folder, embedded_worker=False)
    migrate.upgrade(cfg)
    db = Database.from_settings(cfg)
    queue = RunQueue.from_settings(cfg)
    now = utcnow()
    with db.write() as s:
        fleet = fleet_repo.create_fleet(
            session=s, organisation_id=local_org(session=s),
            name="f", fleet=small_fleet(3), sha256="0" * 64, now=now)
        profile = profile_repo.create_profile(
            session=s, organisation_id=local_org(session=s),
            name="p", profile=small_profile(), sha256="1" * 64, now=now)
        run_id = run_repo.create_run(
            session=s, fleet=fleet, profile=profile,
            privacy={"mechanism": "laplace", "epsilon": 1.0, "sensitivity_kw": 1.0,
                     "delta": None, "seed": 1},
            control=ControlSpec(controller="greedy").as_dict(), accounting={}, steps=4,
            now=now).id
    RunWorker(db=db, queue=queue, settings=cfg).process(run_id)
    queue.close()
    db.dispose()
    return create_app(cfg), create_key(cfg)


APP, KEY = _app()
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@schema.parametrize()
@settings(max_examples=25, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
def test_no_operation_answers_with_a_server_error(case):
    case.call_and_validate(headers=bearer(KEY), checks=[not_a_server_error])
