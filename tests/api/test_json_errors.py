"""A request body that is not JSON is answered 422 naming the line and column where the
JSON breaks (not a character offset presented as a field)."""

from __future__ import annotations

import pytest

from dpflex.api.errors import json_position


def test_json_position_counts_lines_and_columns_from_one() -> None:
    text = '{"a": 1,\n "b": ]\n}'
    assert json_position(text, 0) == (1, 1)
    assert json_position(text, text.index("]")) == (2, 7)
    assert json_position(text, len(text)) == (3, 2)


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_a_broken_json_body_names_its_line_and_column(client) -> None:
    body = '{\n  "fleet_id": 1,\n  "profile_id": ,\n}'
    r = client.post("/api/runs", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    answer = r.json()
    assert answer["error"] == "RequestValidationError"
    assert answer["detail"] == "invalid JSON at line 3, column 17: expecting value", answer
    assert answer["field"] == "body"
    one_line = client.post("/api/runs", content='{"fleet_id": 1,,}',
                           headers={"content-type": "application/json"}).json()
    assert one_line["detail"].startswith("invalid JSON at line 1, column 16"), one_line
