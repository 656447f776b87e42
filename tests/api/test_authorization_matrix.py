"""The authorization matrix, generated from the OpenAPI schema: every operation x every
kind of caller gets the expected 401 / 403 / 404 / 2xx, on SQLite and on PostgreSQL +
Redis.

Callers: anonymous; a viewer, an operator and an admin of ``Local`` (browser sessions:
cookie, CSRF token, same Origin); an admin of another organisation (asking for Local's
objects); a revoked key, an expired key and a read key of Local's admin. What each
operation needs is stated here (:data:`NEEDS`), independently of the code, and must
equal the schema's ``x-dpflex-scope``; an operation missing from this table fails the
test, so a new route cannot skip the matrix.

Every call that must succeed gets a real request (real bodies, real ids, a fresh target
when the call destroys it), so a 2xx means the operation ran, not that it was let
through to a 422.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import timedelta
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update

from dpflex.api.app import create_app
from dpflex.config import Settings
from dpflex.core.controllers import ControlSpec
from dpflex.services import accounts
from dpflex.services.audit import Actor
from dpflex.services.credentials import new_token, token_hash
from dpflex.storage import accounts as account_repo
from dpflex.storage import credentials as cred_repo
from dpflex.storage import pv_sources as source_repo
from dpflex.storage import releases as release_repo
from dpflex.storage import runs as run_repo
from dpflex.storage.clock import utcnow
from dpflex.storage.database import Database
from dpflex.storage.models import ApiKeyRow
from dpflex.worker.queue import RunQueue
from dpflex.worker.runner import RunWorker
from service_support import bearer, fleet_csv, profile_csv, run_body, small_profile

ORIGIN = "http://testserver"
PASSWORD = "matrix password 1234"
PRINCIPALS = ("anonymous", "viewer", "operator", "admin", "other_admin", "revoked_key",
              "expired_key", "read_key")
#: what a caller may do (None: not authenticated)
GRANTED = {"anonymous": None, "viewer": "read", "operator": "operate", "admin": "admin",
           "other_admin": "admin", "revoked_key": None, "expired_key": None,
           "read_key": "read"}
LEVEL = {"read": 1, "operate": 2, "admin": 3}
KEY_PRINCIPALS = {"revoked_key", "expired_key", "read_key"}

#: (method, path) -> (what it needs, whether it names one of Local's objects)
NEEDS: dict[tuple[str, str], tuple[str, bool]] = {
    ("GET", "/api/health"): ("public", False),
    ("POST", "/api/session"): ("public", False),
    ("GET", "/api/session/link/{token}"): ("public", False),
    ("GET", "/api/session"): ("read", False),
    ("DELETE", "/api/session"): ("session", False),
    ("POST", "/api/users/me/password"): ("session", False),
    ("GET", "/api/keys"): ("read", False),
    ("POST", "/api/keys"): ("account", False),
    ("DELETE", "/api/keys/{key_id}"): ("account", True),
    ("GET", "/api/users"): ("admin", False),
    ("POST", "/api/users"): ("admin", False),
    ("PATCH", "/api/users/{user_id}"): ("admin", True),
    ("DELETE", "/api/users/{user_id}"): ("admin", True),
    ("GET", "/api/audit"): ("admin", False),
    ("POST", "/api/fleets"): ("operate", False),
    ("GET", "/api/fleets"): ("read", False),
    ("GET", "/api/fleets/{fleet_id}"): ("read", True),
    ("DELETE", "/api/fleets/{fleet_id}"): ("operate", True),
    ("GET", "/api/fleets/{fleet_id}/buildings.csv"): ("read", True),
    ("GET", "/api/fleets/{fleet_id}/buildings"): ("read", True),
    ("POST", "/api/fleets/fit"): ("operate", True),  # its profile_id is one of Local's
    ("GET", "/api/fleets/fit/{fit_id}"): ("read", True),
    ("POST", "/api/profiles"): ("operate", False),
    ("GET", "/api/profiles"): ("read", False),
    ("GET", "/api/profiles/{profile_id}.csv"): ("read", True),
    ("GET", "/api/profiles/{profile_id}"): ("read", True),
    ("DELETE", "/api/profiles/{profile_id}"): ("operate", True),
    ("GET", "/api/profiles/{profile_id}/figure"): ("read", True),
    ("POST", "/api/profiles/{profile_id}/forecast"): ("operate", True),
    ("GET", "/api/profiles/{profile_id}/forecast"): ("read", True),
    ("GET", "/api/profiles/{profile_id}/forecast.csv"): ("read", True),
    ("DELETE", "/api/profiles/{profile_id}/forecast"): ("operate", True),
    ("POST", "/api/runs"): ("operate", True),
    ("GET", "/api/runs"): ("read", False),
    ("GET", "/api/runs/{run_id}"): ("read", True),
    ("DELETE", "/api/runs/{run_id}"): ("operate", True),
    ("POST", "/api/runs/{run_id}/cancel"): ("operate", True),
    ("GET", "/api/runs/{run_id}/timeseries.csv"): ("read", True),
    ("GET", "/api/runs/{run_id}/buildings.csv"): ("read", True),
    ("GET", "/api/runs/{run_id}/manifest.json"): ("read", True),
    ("GET", "/api/runs/{run_id}/forecasts.csv"): ("read", True),
    ("GET", "/api/runs/{run_id}/figures"): ("read", True),
    ("GET", "/api/runs/{run_id}/figures/{name}"): ("read", True),
    ("GET", "/api/runs/{run_id}/live"): ("read", True),
    ("GET", "/api/runs/{run_id}/events"): ("read", True),
    ("GET", "/api/runs/{run_id}/violations"): ("read", True),
    ("GET", "/api/runs/{run_id}/buildings/{building_id}/trace"): ("read", True),
    ("GET", "/api/compare"): ("read", True),
    ("POST", "/api/demo"): ("operate", False),
    ("POST", "/api/privacy/accounting"): ("read", False),
    ("GET", "/api/templates/fleet.csv"): ("read", False),
    ("GET", "/api/templates/profile.csv"): ("read", False),
    ("POST", "/api/runs/{run_id}/releases"): ("operate", True),
    ("GET", "/api/runs/{run_id}/releases/preview"): ("read", True),
    ("GET", "/api/releases"): ("read", False),
    ("GET", "/api/releases/{release_id}"): ("read", True),
    ("DELETE", "/api/releases/{release_id}"): ("operate", True),
    ("GET", "/api/releases/{release_id}/audit"): ("operate", True),
    ("GET", "/api/profiles/{profile_id}/ledger"): ("read", True),
    ("GET", "/api/organisation/privacy-budget"): ("read", False),
    ("PATCH", "/api/organisation"): ("admin", False),
    ("GET", "/api/pv-sources"): ("read", False),
    ("POST", "/api/pv-sources"): ("admin", False),
    ("GET", "/api/pv-sources/{source_id}"): ("read", True),
    ("PATCH", "/api/pv-sources/{source_id}"): ("admin", True),
    ("GET", "/api/pv-sources/{source_id}/ledger"): ("read", True),
    ("POST", "/api/live"): ("operate", True),  # its fleet and PV source are Local's
    ("GET", "/api/live"): ("read", False),
    ("GET", "/api/live/{session_id}"): ("read", True),
    ("PATCH", "/api/live/{session_id}"): ("operate", True),
    ("DELETE", "/api/live/{session_id}"): ("admin", True),
    ("POST", "/api/live/{session_id}/telemetry"): ("operate", True),
    ("GET", "/api/live/{session_id}/commands"): ("read", True),
    ("GET", "/api/live/{session_id}/steps"): ("read", True),
    ("GET", "/api/live/{session_id}/status"): ("read", True),
    ("GET", "/api/live/{session_id}/events"): ("read", True),
}


#: The one exception to the rules above: the key revoked is a viewer's, and a user who is
#: neither its owner nor an admin does not see it (404, as for another organisation's).
NOT_YOURS = {(("DELETE", "/api/keys/{key_id}"), "operator")}


def expected_status(needs: str, names_local_object: bool, principal: str,
                    success: int, operation: tuple[str, str] | None = None) -> int:
    """The status the matrix expects (the rules of the issue, written out)."""
    if (operation, principal) in NOT_YOURS:
        return 404
    if needs == "public":
        return success
    granted = GRANTED[principal]
    if granted is None:
        return 401
    if needs == "session" and principal in KEY_PRINCIPALS:
        return 403
    if needs == "account" and principal in KEY_PRINCIPALS and granted != "admin":
        return 403
    level = "read" if needs in ("session", "account") else needs
    if LEVEL[granted] < LEVEL[level]:
        return 403
    if names_local_object and principal == "other_admin":
        return 404
    return success


@dataclass
class World:
    """Local (org A) with a viewer, an operator and an admin, their objects and keys;
    Other (org B) with an admin; a client of the app (no worker: runs stay queued)."""

    settings: Settings
    db: Database
    client: TestClient
    users: dict[str, Any] = field(default_factory=dict)
    fleet_id: int = 0
    profile_id: int = 0
    run_id: int = 0
    #: a succeeded, unseeded run (releasable) and one release of it
    release_run_id: int = 0
    release_id: int = 0
    #: Local's default PV source (the profile's)
    source_id: int = 0
    #: a running live session of Local's fleet, and a stopped one (its event stream ends)
    live_id: int = 0
    stopped_live_id: int = 0
    counter: itertools.count = field(default_factory=itertools.count)

    def user(self, role: str, org: str = "Local") -> Any:
        n = next(self.counter)
        return accounts.create_user(self.db, organisation=org, email=f"{role}{n}@{org}.example",
                                    role=role, password=PASSWORD, actor_name="tests")[0]

    def session_headers(self, user: Any) -> dict[str, str]:
        new = accounts.start_session(self.db, self.settings, user)
        return {"cookie": f"dpflex_session={new.token}", "x-csrf-token": new.csrf_token,
                "origin": ORIGIN}

    def headers(self, principal: str, *, fresh: bool = False) -> dict[str, str]:
        """Request headers of ``principal``; ``fresh``: a throwaway user of the same role
        (for calls that end the caller's sessions)."""
        if principal == "anonymous":
            return {}
        if principal in KEY_PRINCIPALS:
            return bearer(self.users[principal])
        role, org = {"viewer": ("viewer", "Local"), "operator": ("operator", "Local"),
                     "admin": ("admin", "Local"), "other_admin": ("admin", "Other")}[principal]
        user = self.user(role, org) if fresh else self.users[principal]
        return self.session_headers(user)

    def upload(self, kind: str) -> int:
        text = fleet_csv(3) if kind == "fleets" else profile_csv(3)
        r = self.client.post(f"/api/{kind}", files={"file": (f"{kind}.csv", text, "text/csv")},
                             headers=bearer(self.users["admin_key"]))
        assert r.status_code == 201, r.text
        return int(r.json()["id"])

    def queued_run(self) -> int:
        r = self.client.post("/api/runs", json=run_body(self.fleet_id, self.profile_id),
                             headers=bearer(self.users["admin_key"]))
        assert r.status_code == 202, r.text
        return int(r.json()["id"])

    def finished_run(self) -> int:
        run_id = self.queued_run()
        r = self.client.post(f"/api/runs/{run_id}/cancel",
                             headers=bearer(self.users["admin_key"]))
        assert r.status_code == 200, r.text
        return run_id

    def release(self) -> int:
        r = self.client.post(f"/api/runs/{self.release_run_id}/releases",
                             headers=bearer(self.users["admin_key"]))
        assert r.status_code == 201, r.text
        return int(r.json()["id"])

    def live_session(self, *, stopped: bool = False) -> int:
        r = self.client.post("/api/live", json=_live_body(self),
                             headers=bearer(self.users["admin_key"]))
        assert r.status_code == 201, r.text
        session_id = int(r.json()["id"])
        if stopped:
            r = self.client.patch(f"/api/live/{session_id}", json={"stop": True},
                                  headers=bearer(self.users["admin_key"]))
            assert r.status_code == 200, r.text
        return session_id

    def key_of(self, user: Any, scope: str) -> tuple[str, str]:
        row, key = accounts.create_key(self.db, user_id=user.id, scope=scope, actor=Actor(
            organisation_id=user.organisation_id, user_id=user.id, name="tests"))
        return row.id, key


def _world(settings: Settings) -> World:
    db = Database.from_settings(settings)
    app = create_app(settings.model_copy(update={"embedded_worker": False}))
    client = TestClient(app)
    client.__enter__()
    w = World(settings=settings, db=db, client=client)
    for name, role, org in (("viewer", "viewer", "Local"), ("operator", "operator", "Local"),
                            ("admin", "admin", "Local"), ("other_admin", "admin", "Other")):
        w.users[name] = w.user(role, org)
    admin = w.users["admin"]
    w.users["admin_key"] = w.key_of(admin, "admin")[1]
    w.users["read_key"] = w.key_of(admin, "read")[1]
    revoked_id, w.users["revoked_key"] = w.key_of(admin, "admin")
    expired_id, w.users["expired_key"] = w.key_of(admin, "admin")
    with db.write() as s:
        cred_repo.revoke_key(session=s, key_id=revoked_id, now=utcnow())
        s.execute(update(ApiKeyRow).where(ApiKeyRow.id == expired_id)
                  .values(expires_at=utcnow() - timedelta(seconds=1)))
    w.fleet_id, w.profile_id = w.upload("fleets"), w.upload("profiles")
    r = w.client.post(f"/api/profiles/{w.profile_id}/forecast",
                      headers=bearer(w.users["admin_key"]),
                      files={"file": ("forecast.csv", _forecast_csv(), "text/csv")})
    assert r.status_code == 201, r.text
    # a succeeded run, run by a real worker
    with db.write() as s:
        from dpflex.storage import fleets as fleet_repo
        from dpflex.storage import profiles as profile_repo

        fleet = fleet_repo.get_fleet(session=s, fleet_id=w.fleet_id)
        profile = profile_repo.get_profile(session=s, profile_id=w.profile_id)
        assert fleet is not None and profile is not None
        w.run_id, w.release_run_id = (run_repo.create_run(
            session=s, fleet=fleet, profile=profile,
            privacy={"mechanism": "laplace", "epsilon": 1.0, "sensitivity_kw": 1.0,
                     "delta": None, "seed": seed},
            control=ControlSpec(controller="greedy").as_dict(), accounting={}, steps=4,
            now=utcnow()).id for seed in (1, None))
        local = account_repo.get_organisation_by_name(session=s, name="Local")
        assert local is not None
        release_repo.set_budget(session=s, organisation_id=local.id, epsilon_per_day=1e6,
                                delta=1e-6)
        w.source_id = profile.pv_source_id
        source_repo.update_source(session=s, source_id=w.source_id,
                                  values={"sensitivity_kw": 1.0})
    queue = RunQueue.from_settings(settings)
    for run_id in (w.run_id, w.release_run_id):
        assert RunWorker(db=db, queue=queue, settings=settings).process(run_id) == "succeeded"
    queue.close()
    w.release_id = w.release()
    w.live_id, w.stopped_live_id = w.live_session(), w.live_session(stopped=True)
    return w


def _live_body(w: World) -> dict[str, Any]:
    """A live session of Local's fleet on its PV source, a day of ten-minute steps from a
    t_0 in the past on a clock at the wall's pace (seeded: no public link)."""
    return {"fleet_id": w.fleet_id, "pv_source_id": w.source_id,
            "privacy": {"epsilon_per_day": 50.0, "delta": 1e-6, "seed": 3},
            "control": {"controller": "greedy", "forecast": "persistence"},
            "start_at": "2024-07-01T12:00:00Z", "clock": {"speed": 1.0}}


def _live(path: str, success: int = 200, **kwargs: Any) -> Call:
    def call(w: World, principal: str) -> tuple[str, dict[str, Any], int]:
        return path.format(session_id=w.live_id), {"headers": w.headers(principal),
                                                   **kwargs}, success
    return call


Call = Callable[[World, str], tuple[str, dict[str, Any], int]]


def _simple(path: str, success: int = 200, **kwargs: Any) -> Call:
    def call(w: World, principal: str) -> tuple[str, dict[str, Any], int]:
        filled = path.format(fleet_id=w.fleet_id, profile_id=w.profile_id, run_id=w.run_id,
                             name="tracking")
        return filled, {"headers": w.headers(principal), **kwargs}, success
    return call


def _fresh(make: Callable[[World], str], success: int, **kwargs: Any) -> Call:
    """A call on a target made for it (the call destroys or changes it)."""
    def call(w: World, principal: str) -> tuple[str, dict[str, Any], int]:
        return make(w), {"headers": w.headers(principal), **kwargs}, success
    return call


def _session_ending(path: str, success: int, json_body: dict[str, Any] | None = None) -> Call:
    def call(w: World, principal: str) -> tuple[str, dict[str, Any], int]:
        kwargs: dict[str, Any] = {"headers": w.headers(principal, fresh=True)}
        if json_body is not None:
            kwargs["json"] = json_body
        return path, kwargs, success
    return call


def _sign_in(w: World, principal: str) -> tuple[str, dict[str, Any], int]:
    user = w.user("viewer")
    headers = w.headers(principal)
    return "/api/session", {"headers": headers, "json": {"email": user.email,
                                                         "password": PASSWORD}}, 200


def _link(w: World, principal: str) -> tuple[str, dict[str, Any], int]:
    user = w.user("viewer")
    token = new_token()
    now = utcnow()
    with w.db.write() as s:
        cred_repo.create_link(session=s, user_id=user.id, token_hash=token_hash(token),
                              now=now, expires_at=now + timedelta(hours=1))
    return f"/api/session/link/{token}", {"headers": w.headers(principal),
                                          "follow_redirects": False}, 303


def _upload(kind: str) -> Call:
    def call(w: World, principal: str) -> tuple[str, dict[str, Any], int]:
        text = fleet_csv(3) if kind == "fleets" else profile_csv(3)
        return f"/api/{kind}", {"headers": w.headers(principal),
                                "files": {"file": (f"{kind}.csv", text, "text/csv")}}, 201
    return call


def _telemetry_csv() -> str:
    """25 hourly samples of one building over the matrix's profile (``profile_csv(3)``)."""
    from datetime import timedelta

    start = small_profile(3).timestamp[0]
    lines = ["timestamp,building_id,temp_indoor_c,hvac_on,hvac_power_kw"]
    lines += [f"{(start + timedelta(hours=k)).isoformat()},b1,23.0,{k % 2},5.6"
              for k in range(25)]
    return "\n".join(lines) + "\n"


def _fit_request(w: World, headers: dict[str, str]) -> dict[str, Any]:
    return {"headers": headers, "data": {"profile_id": str(w.profile_id)},
            "files": {"file": ("telemetry.csv", _telemetry_csv(), "text/csv")}}


def _fit(w: World, principal: str) -> tuple[str, dict[str, Any], int]:
    return "/api/fleets/fit", _fit_request(w, w.headers(principal)), 202


def _fit_job(w: World) -> str:
    r = w.client.post("/api/fleets/fit", **_fit_request(w, bearer(w.users["admin_key"])))
    assert r.status_code == 202, r.text
    return f"/api/fleets/fit/{r.json()['id']}"


def _viewer_key(w: World) -> str:
    return f"/api/keys/{w.key_of(w.users['viewer'], 'read')[0]}"


def _new_user(w: World) -> str:
    return f"/api/users/{w.user('viewer').id}"


def _new_user_body(w: World, principal: str) -> tuple[str, dict[str, Any], int]:
    n = next(w.counter)
    return "/api/users", {"headers": w.headers(principal), "json": {
        "email": f"new{n}@example.org", "role": "viewer", "password": PASSWORD}}, 201


def _forecast_csv() -> str:
    """A vendor forecast of the matrix's profile (``profile_csv(3)``): every step issued at
    its own start, for itself and the next step."""
    p = small_profile(3)
    lines = ["issued_at,timestamp,pv_kw"]
    for k in range(p.steps):
        for h in (0, 1):
            if k + h < p.steps:
                lines.append(f"{p.timestamp[k].isoformat()},{p.timestamp[k + h].isoformat()},"
                             f"{float(p.pv_kw[k])!r}")
    return "\n".join(lines) + "\n"


def _profile_with_forecast(w: World) -> str:
    profile_id = w.upload("profiles")
    r = w.client.post(f"/api/profiles/{profile_id}/forecast", headers=bearer(w.users["admin_key"]),
                      files={"file": ("forecast.csv", _forecast_csv(), "text/csv")})
    assert r.status_code == 201, r.text
    return f"/api/profiles/{profile_id}/forecast"


CALLS: dict[tuple[str, str], Call] = {
    ("GET", "/api/health"): _simple("/api/health"),
    ("POST", "/api/session"): _sign_in,
    ("GET", "/api/session/link/{token}"): _link,
    ("GET", "/api/session"): _simple("/api/session"),
    ("DELETE", "/api/session"): _session_ending("/api/session", 204),
    ("POST", "/api/users/me/password"): _session_ending(
        "/api/users/me/password", 200,
        {"current_password": PASSWORD, "new_password": "another long password"}),
    ("GET", "/api/keys"): _simple("/api/keys"),
    ("POST", "/api/keys"): _simple("/api/keys", 201, json={"scope": "read"}),
    ("DELETE", "/api/keys/{key_id}"): _fresh(_viewer_key, 204),
    ("GET", "/api/users"): _simple("/api/users"),
    ("POST", "/api/users"): _new_user_body,
    ("PATCH", "/api/users/{user_id}"): _fresh(_new_user, 200, json={"role": "operator"}),
    ("DELETE", "/api/users/{user_id}"): _fresh(_new_user, 204),
    ("GET", "/api/audit"): _simple("/api/audit"),
    ("POST", "/api/fleets"): _upload("fleets"),
    ("GET", "/api/fleets"): _simple("/api/fleets"),
    ("GET", "/api/fleets/{fleet_id}"): _simple("/api/fleets/{fleet_id}"),
    ("DELETE", "/api/fleets/{fleet_id}"): _fresh(
        lambda w: f"/api/fleets/{w.upload('fleets')}", 204),
    ("GET", "/api/fleets/{fleet_id}/buildings.csv"): _simple(
        "/api/fleets/{fleet_id}/buildings.csv"),
    ("GET", "/api/fleets/{fleet_id}/buildings"): _simple("/api/fleets/{fleet_id}/buildings"),
    ("POST", "/api/fleets/fit"): _fit,
    ("GET", "/api/fleets/fit/{fit_id}"): _fresh(_fit_job, 200),
    ("POST", "/api/profiles"): _upload("profiles"),
    ("GET", "/api/profiles"): _simple("/api/profiles"),
    ("GET", "/api/profiles/{profile_id}.csv"): _simple("/api/profiles/{profile_id}.csv"),
    ("GET", "/api/profiles/{profile_id}"): _simple("/api/profiles/{profile_id}"),
    ("DELETE", "/api/profiles/{profile_id}"): _fresh(
        lambda w: f"/api/profiles/{w.upload('profiles')}", 204),
    ("GET", "/api/profiles/{profile_id}/figure"): _simple("/api/profiles/{profile_id}/figure"),
    ("POST", "/api/profiles/{profile_id}/forecast"): lambda w, p: (
        f"/api/profiles/{w.profile_id}/forecast", {
            "headers": w.headers(p),
            "files": {"file": ("forecast.csv", _forecast_csv(), "text/csv")}}, 201),
    ("GET", "/api/profiles/{profile_id}/forecast"): _simple(
        "/api/profiles/{profile_id}/forecast"),
    ("GET", "/api/profiles/{profile_id}/forecast.csv"): _simple(
        "/api/profiles/{profile_id}/forecast.csv"),
    ("DELETE", "/api/profiles/{profile_id}/forecast"): _fresh(_profile_with_forecast, 204),
    ("POST", "/api/runs"): lambda w, p: ("/api/runs", {
        "headers": w.headers(p), "json": run_body(w.fleet_id, w.profile_id)}, 202),
    ("GET", "/api/runs"): _simple("/api/runs"),
    ("GET", "/api/runs/{run_id}"): _simple("/api/runs/{run_id}"),
    ("DELETE", "/api/runs/{run_id}"): _fresh(lambda w: f"/api/runs/{w.finished_run()}", 204),
    ("POST", "/api/runs/{run_id}/cancel"): _fresh(
        lambda w: f"/api/runs/{w.queued_run()}/cancel", 200),
    ("GET", "/api/runs/{run_id}/timeseries.csv"): _simple("/api/runs/{run_id}/timeseries.csv"),
    ("GET", "/api/runs/{run_id}/buildings.csv"): _simple("/api/runs/{run_id}/buildings.csv"),
    ("GET", "/api/runs/{run_id}/manifest.json"): _simple("/api/runs/{run_id}/manifest.json"),
    ("GET", "/api/runs/{run_id}/forecasts.csv"): _simple("/api/runs/{run_id}/forecasts.csv"),
    ("GET", "/api/runs/{run_id}/figures"): _simple("/api/runs/{run_id}/figures"),
    ("GET", "/api/runs/{run_id}/figures/{name}"): _simple("/api/runs/{run_id}/figures/{name}"),
    ("GET", "/api/runs/{run_id}/live"): _simple("/api/runs/{run_id}/live"),
    ("GET", "/api/runs/{run_id}/events"): _simple("/api/runs/{run_id}/events"),
    ("GET", "/api/runs/{run_id}/violations"): _simple("/api/runs/{run_id}/violations"),
    ("GET", "/api/runs/{run_id}/buildings/{building_id}/trace"): _simple(
        "/api/runs/{run_id}/buildings/b0002/trace"),
    ("GET", "/api/compare"): lambda w, p: ("/api/compare", {
        "headers": w.headers(p), "params": {"run_ids": [w.run_id]}}, 200),
    ("POST", "/api/demo"): _simple("/api/demo"),
    ("POST", "/api/privacy/accounting"): _simple("/api/privacy/accounting", json={
        "privacy": {"epsilon": 0.5, "sensitivity_kw": 3.0}, "steps": 10, "t_step_h": 0.5}),
    ("GET", "/api/templates/fleet.csv"): _simple("/api/templates/fleet.csv"),
    ("GET", "/api/templates/profile.csv"): _simple("/api/templates/profile.csv"),
    ("POST", "/api/runs/{run_id}/releases"): lambda w, p: (
        f"/api/runs/{w.release_run_id}/releases", {"headers": w.headers(p)}, 201),
    ("GET", "/api/runs/{run_id}/releases/preview"): lambda w, p: (
        f"/api/runs/{w.release_run_id}/releases/preview", {"headers": w.headers(p)}, 200),
    ("GET", "/api/releases"): _simple("/api/releases"),
    ("GET", "/api/releases/{release_id}"): lambda w, p: (
        f"/api/releases/{w.release_id}", {"headers": w.headers(p)}, 200),
    ("DELETE", "/api/releases/{release_id}"): _fresh(
        lambda w: f"/api/releases/{w.release()}", 204),
    ("GET", "/api/releases/{release_id}/audit"): lambda w, p: (
        f"/api/releases/{w.release_id}/audit", {"headers": w.headers(p)}, 200),
    ("GET", "/api/profiles/{profile_id}/ledger"): _simple("/api/profiles/{profile_id}/ledger"),
    ("GET", "/api/organisation/privacy-budget"): _simple("/api/organisation/privacy-budget"),
    ("PATCH", "/api/organisation"): _simple("/api/organisation", json={
        "privacy_budget_epsilon_per_day": 1e6}),
    ("GET", "/api/pv-sources"): _simple("/api/pv-sources"),
    ("POST", "/api/pv-sources"): lambda w, p: ("/api/pv-sources", {
        "headers": w.headers(p), "json": {"name": f"site {next(w.counter)}"}}, 201),
    ("GET", "/api/pv-sources/{source_id}"): lambda w, p: (
        f"/api/pv-sources/{w.source_id}", {"headers": w.headers(p)}, 200),
    ("PATCH", "/api/pv-sources/{source_id}"): lambda w, p: (
        f"/api/pv-sources/{w.source_id}", {"headers": w.headers(p),
                                           "json": {"latitude": 40.0, "longitude": -105.0}}, 200),
    ("GET", "/api/pv-sources/{source_id}/ledger"): lambda w, p: (
        f"/api/pv-sources/{w.source_id}/ledger", {"headers": w.headers(p)}, 200),
    ("POST", "/api/live"): lambda w, p: ("/api/live", {
        "headers": w.headers(p), "json": _live_body(w)}, 201),
    ("GET", "/api/live"): _simple("/api/live"),
    ("GET", "/api/live/{session_id}"): _live("/api/live/{session_id}"),
    ("PATCH", "/api/live/{session_id}"): _live("/api/live/{session_id}",
                                               json={"mode": "dispatch"}),
    ("DELETE", "/api/live/{session_id}"): _fresh(
        lambda w: f"/api/live/{w.live_session()}", 204),
    ("POST", "/api/live/{session_id}/telemetry"): _live(
        "/api/live/{session_id}/telemetry", json={"buildings": [{
            "building_id": "b0001", "valid_at": "2024-07-01T12:00:00Z",
            "temp_indoor_c": 23.0, "hvac_on": 0}]}),
    ("GET", "/api/live/{session_id}/commands"): _live("/api/live/{session_id}/commands"),
    ("GET", "/api/live/{session_id}/steps"): _live("/api/live/{session_id}/steps"),
    ("GET", "/api/live/{session_id}/status"): _live("/api/live/{session_id}/status"),
    # the stopped session's stream: its session event, its end, and it closes
    ("GET", "/api/live/{session_id}/events"): lambda w, p: (
        f"/api/live/{w.stopped_live_id}/events", {"headers": w.headers(p)}, 200),
}


LISTS = {"/api/fleets": "fleet_id", "/api/profiles": "profile_id", "/api/runs": "run_id",
         "/api/releases": "release_id", "/api/live": "live_id"}


def _operations(client: TestClient) -> dict[tuple[str, str], dict[str, Any]]:
    paths = client.get("/openapi.json").json()["paths"]
    return {(method.upper(), path): op for path, ops in paths.items()
            for method, op in ops.items() if path.startswith("/api")}


def test_every_operation_answers_every_caller_as_the_rules_say(settings: Settings) -> None:
    w = _world(settings)
    try:
        operations = _operations(w.client)
        assert set(operations) == set(NEEDS), (
            f"operations without a matrix row: {sorted(set(operations) - set(NEEDS))}; "
            f"rows without an operation: {sorted(set(NEEDS) - set(operations))}")
        assert set(CALLS) == set(NEEDS)
        declared = {key: op.get("x-dpflex-scope") for key, op in operations.items()}
        assert declared == {key: needs for key, (needs, _) in NEEDS.items()}
        for key, op in operations.items():
            schemes = {name for requirement in op.get("security", []) for name in requirement}
            assert schemes == (set() if NEEDS[key][0] == "public"
                               else {"apiKey", "sessionCookie"}), key
        wrong: list[str] = []
        checked = 0
        for (method, path), (needs, names_local) in NEEDS.items():
            for principal in PRINCIPALS:
                url, kwargs, success = CALLS[(method, path)](w, principal)
                want = expected_status(needs, names_local, principal, success, (method, path))
                w.client.cookies.clear()  # each call with its own credentials only
                r = w.client.request(method, url, **kwargs)
                checked += 1
                if r.status_code != want:
                    wrong.append(f"{method} {path} as {principal}: {r.status_code} "
                                 f"(expected {want}) {r.text[:160]}")
                elif want == 200 and principal == "other_admin" and method == "GET" and \
                        path in LISTS:
                    local = getattr(w, LISTS[path])
                    assert local not in {o["id"] for o in r.json()}, \
                        f"{path} shows Local's objects to Other"
        assert not wrong, f"{len(wrong)} of {checked} calls:\n" + "\n".join(wrong)
        assert checked == len(NEEDS) * len(PRINCIPALS)
        print(f"authorization matrix: {len(NEEDS)} operations x {len(PRINCIPALS)} callers "
              f"= {checked} calls")
    finally:
        w.client.__exit__(None, None, None)
        w.db.dispose()


@pytest.mark.parametrize("principal", PRINCIPALS)
def test_the_expected_statuses_follow_the_rules(principal: str) -> None:
    """The matrix's expectation itself: anonymous and dead keys 401 on every guarded
    operation, a read key 403 on every write, another organisation's admin 404 on
    Local's objects."""
    for (method, _path), (needs, names_local) in NEEDS.items():
        got = expected_status(needs, names_local, principal, 200)
        if needs == "public":
            assert got == 200
        elif principal in ("anonymous", "revoked_key", "expired_key"):
            assert got == 401
        elif principal == "read_key" and method != "GET" and needs != "read":
            assert got == 403
        elif principal == "other_admin" and names_local:
            assert got == 404
