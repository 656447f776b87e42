"""Every request example of the OpenAPI schema (what the docs page at /docs fills in) is
accepted by the API as written: the test walks /openapi.json, posts each example body to
its operation and expects a 2xx answer."""

from __future__ import annotations

from typing import Any

import pytest


def _resolve(spec: dict[str, Any], schema: dict[str, Any]) -> dict[str, Any]:
    ref = schema.get("$ref")
    if ref is None:
        return schema
    node: Any = spec
    for part in ref.removeprefix("#/").split("/"):
        node = node[part]
    return dict(node)


def request_examples(spec: dict[str, Any]) -> list[tuple[str, str, Any]]:
    """(method, path, body) of every JSON request example of ``spec``: the media type's
    ``example`` and ``examples``, and the ``examples`` of its (referenced) schema."""
    found = []
    for path, operations in spec["paths"].items():
        for method, operation in operations.items():
            content = (operation.get("requestBody") or {}).get("content", {})
            media = content.get("application/json")
            if media is None:
                continue
            bodies = []
            if "example" in media:
                bodies.append(media["example"])
            bodies += [e["value"] for e in media.get("examples", {}).values() if "value" in e]
            bodies += list(_resolve(spec, media.get("schema", {})).get("examples", []))
            found += [(method.upper(), path, body) for body in bodies]
    return found


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_every_openapi_request_example_is_accepted(idle_client) -> None:
    demo = idle_client.post("/api/demo")
    assert demo.status_code in (200, 201), demo.text
    # the examples name the demo's fleet and profile: ids 1 on a new database
    ids = demo.json()["fleet"]["id"], demo.json()["profile"]["id"]
    assert ids == (1, 1), demo.json()
    # a live session releases within the organisation's budget, against its source's ΔQ:
    # an admin sets both first
    budget = idle_client.patch("/api/organisation", json={"privacy_budget_epsilon_per_day": 10})
    assert budget.status_code == 200, budget.text
    source = idle_client.patch("/api/pv-sources/1", json={"sensitivity_kw": 3.0})
    assert source.status_code == 200, source.text
    examples = request_examples(idle_client.get("/openapi.json").json())
    operations = {(method, path) for method, path, _ in examples}
    assert {("POST", "/api/runs"), ("POST", "/api/privacy/accounting"), ("POST", "/api/live"),
            ("PATCH", "/api/live/{session_id}"),
            ("POST", "/api/live/{session_id}/telemetry")} <= operations
    (live_example,) = [body for method, path, body in examples
                       if (method, path) == ("POST", "/api/live")]
    for method, path, body in examples:
        if "{session_id}" in path:  # each on a session of its own, made by the example
            made = idle_client.post("/api/live", json=live_example)
            assert made.status_code == 201, made.text
            path = path.replace("{session_id}", str(made.json()["id"]))
        assert "{" not in path, path  # an example on a path with parameters needs them here
        r = idle_client.request(method, path, json=body)
        assert 200 <= r.status_code < 300, (method, path, body, r.text)
