"""The run service's reads, cancel and delete: a run is read only by its organisation;
cancelling ends a queued run at once and asks a running one to stop (audited in the
change's transaction, with the status it left); a queued or running run is not deleted,
a finished one is (audited); results are there once a run has succeeded; the messages
name no routes."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from dpflex.core.errors import ConflictError, NotFoundError
from dpflex.services import datasets
from dpflex.services import runs as run_service
from dpflex.services.audit import Actor
from dpflex.storage import runs as run_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import AuditRow, RunRow
from service_fixtures import operator_actor as _actor
from service_support import fleet_csv, profile_csv


def _queued_runs(db: Database, settings, actor: Actor, n: int) -> list[RunRow]:
    def file(text: str) -> datasets.UploadedFile:
        return datasets.UploadedFile(name="x", data=text.encode(), file_name="x.csv")

    fleet = datasets.store_fleet(db, settings, actor, file(fleet_csv(3))).row
    profile = datasets.store_profile(db, settings, actor, file(profile_csv())).row
    with db.write() as session:
        return [run_repo.create_run(session=session, fleet=fleet, profile=profile,
                                    privacy={}, control={"controller": "greedy"},
                                    accounting={}, steps=4, now=utcnow())
                for _ in range(n)]


def _audit(db: Database, action: str) -> list[tuple[str | None, dict | None]]:
    with db.read() as session:
        return [(r.target, r.detail) for r in session.scalars(
            select(AuditRow).where(AuditRow.action == action).order_by(AuditRow.id))]


def test_a_run_is_read_and_listed_by_its_organisation_only(db, settings):
    actor = _actor(db)
    runs = _queued_runs(db, settings, actor, 3)
    other = _actor(db, "Other")
    view = run_service.read_run(db, actor.organisation_id, runs[0].id)
    assert view.row.id == runs[0].id
    assert view.site_utc_offset_minutes == -300  # the profile starts at -05:00
    with pytest.raises(NotFoundError):
        run_service.read_run(db, other.organisation_id, runs[0].id)
    page, total = run_service.list_runs(
        db, run_service.RunFilter(organisation_id=actor.organisation_id), sort="created",
        descending=True, limit=2, offset=0)
    assert [v.row.id for v in page] == [runs[2].id, runs[1].id] and total == 3
    assert all(v.site_utc_offset_minutes == -300 for v in page)
    empty, none = run_service.list_runs(
        db, run_service.RunFilter(organisation_id=other.organisation_id), sort="created",
        descending=True, limit=10, offset=0)
    assert (empty, none) == ([], 0)


def test_cancel_ends_a_queued_run_and_asks_a_running_one_to_stop(db, settings):
    actor = _actor(db)
    queued, running = _queued_runs(db, settings, actor, 2)
    with db.write() as session:
        assert run_repo.claim_run(session=session, run_id=running.id, owner="w1",
                                  now=utcnow(), lease_s=30.0)
    view, status = run_service.cancel_run(db, actor, queued.id)
    assert (status, view.row.status) == ("cancelled", "cancelled")
    view, status = run_service.cancel_run(db, actor, running.id)
    assert status == "running" and view.row.cancel_requested
    assert _audit(db, "cancel") == [(f"run {queued.id}", {"status": "cancelled"}),
                                    (f"run {running.id}", {"status": "running"})]
    with pytest.raises(NotFoundError):
        run_service.cancel_run(db, _actor(db, "Other"), queued.id)


def test_delete_refuses_an_active_run_and_deletes_a_finished_one(db, settings):
    actor = _actor(db)
    (run,) = _queued_runs(db, settings, actor, 1)
    with pytest.raises(ConflictError, match=f"run {run.id} is queued: cancel it first"):
        run_service.delete_run(db, actor, run.id)
    with pytest.raises(NotFoundError):
        run_service.delete_run(db, _actor(db, "Other"), run.id)
    run_service.cancel_run(db, actor, run.id)
    run_service.delete_run(db, actor, run.id)
    assert _audit(db, "delete") == [(f"run {run.id}", None)]
    with pytest.raises(NotFoundError):
        run_service.get_run(db, actor.organisation_id, run.id)


def test_results_exist_once_a_run_has_succeeded(db, settings):
    actor = _actor(db)
    (run,) = _queued_runs(db, settings, actor, 1)
    for read in (lambda: run_service.run_result(db, actor.organisation_id, run.id,
                                                ["timeseries"]),
                 lambda: run_service.building_record(db, actor.organisation_id, run.id),
                 lambda: run_service.recorded_forecasts(db, actor.organisation_id, run.id)):
        with pytest.raises(ConflictError, match="its results exist once it has succeeded"):
            read()


def test_no_service_builds_a_route_or_url():
    """Every string a service module writes (its docstrings aside) is free of the API's
    and the public page's paths: services return values, routers make links."""
    import ast
    import pkgutil
    from pathlib import Path

    import dpflex.services

    found = []
    for info in pkgutil.iter_modules(dpflex.services.__path__):
        path = Path(dpflex.services.__path__[0]) / f"{info.name}.py"
        tree = ast.parse(path.read_text())
        docs = {id(n.body[0].value) for n in ast.walk(tree)
                if isinstance(n, ast.Module | ast.FunctionDef | ast.ClassDef)
                and n.body and isinstance(n.body[0], ast.Expr)
                and isinstance(n.body[0].value, ast.Constant)}
        for node in ast.walk(tree):
            if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                    and id(node) not in docs
                    and any(p in node.value for p in ("/api/", "/public/", "/runs/"))):
                found.append(f"{info.name}.py:{node.lineno}: {node.value!r}")
    assert found == []
