"""GET /api/meta serves the core's enumerations (each defined once there), and the API's
request and response schemas accept exactly those names."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from dpflex.core.accounting import MECHANISMS
from dpflex.core.audit_actions import ACTIONS
from dpflex.core.controllers import CONTROLLERS
from dpflex.core.forecast.spec import FORECASTERS
from dpflex.core.roles import Role, key_scopes
from dpflex.core.run_lifecycle import RunStatus


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_meta_serves_the_cores_enumerations(client) -> None:
    meta = client.get("/api/meta")
    assert meta.status_code == 200
    body = meta.json()
    assert body["controllers"] == list(CONTROLLERS) == ["miqp", "greedy"]
    assert body["forecasters"] == list(FORECASTERS)
    assert body["mechanisms"] == list(MECHANISMS) == ["laplace", "gaussian"]
    assert body["run_statuses"] == [s.value for s in RunStatus]
    assert body["roles"] == ["viewer", "operator", "admin"]
    assert body["key_scopes"] == {"viewer": ["read"], "operator": ["read", "operate"],
                                  "admin": ["read", "operate", "admin"]}
    assert body["key_scopes"] == {r.value: list(key_scopes(r.value)) for r in Role}
    assert body["audit_actions"] == list(ACTIONS)
    assert TestClient(client.app).get("/api/meta").status_code == 401  # signed-in callers


def test_the_schemas_enumerate_the_cores_names() -> None:
    from dpflex.api.app import create_app

    schema = create_app().openapi()
    parts = schema["components"]["schemas"]
    assert parts["ControlIn"]["properties"]["controller"]["enum"] == list(CONTROLLERS)
    assert parts["ControlIn"]["properties"]["forecast"]["enum"] == list(FORECASTERS)
    assert parts["PrivacyIn"]["properties"]["mechanism"]["enum"] == list(MECHANISMS)
    assert parts["RunOut"]["properties"]["status"]["enum"] == [s.value for s in RunStatus]
    assert parts["UserOut"]["properties"]["role"]["enum"] == [r.value for r in Role]
    params = {p["name"]: p for p in schema["paths"]["/api/runs"]["get"]["parameters"]}
    status = params["status"]["schema"]["anyOf"][0]
    assert status["enum"] == [s.value for s in RunStatus]


def test_the_dashboard_copies_no_enumeration() -> None:
    """The browser reads the names from GET /api/meta: no script of the dashboard writes
    out a list of them (two of their names in a row, as a JavaScript list would)."""
    from pathlib import Path

    from dpflex.core.enumerations import enumerations

    scripts = {p.name: p.read_text() for p in
               (Path(__file__).resolve().parents[2] / "frontend" / "js").glob("*.js")}
    copies = []
    for name, values in enumerations().items():
        if not isinstance(values, list) or len(values) < 2:
            continue
        for a, b in zip(values, values[1:], strict=False):
            pair = f'"{a}", "{b}"'
            copies += [f"{script}: {name} ({pair})" for script, text in scripts.items()
                       if pair in text]
    assert copies == []
