"""JSON uploads are read straight into the readers' table (no CSV text re-parsed): a JSON
upload stores exactly what the equivalent CSV upload stores, and a bad JSON cell is
reported on its row and column like a bad CSV cell."""

from __future__ import annotations

import csv
import io
from typing import Any

import pytest
from sqlalchemy import select

from dpflex.storage.database import Database
from dpflex.storage.models import Base
from service_support import fleet_csv, profile_csv, upload_fleet, upload_profile

#: Columns that differ between two uploads of the same content by nature.
_OWN = {"id", "name", "file_name", "created_at"}


def _items(text: str) -> list[dict[str, Any]]:
    """The CSV's rows as JSON objects (numbers as numbers, other cells as strings)."""
    items = []
    for row in csv.DictReader(io.StringIO(text)):
        item: dict[str, Any] = {}
        for column, cell in row.items():
            try:
                item[column] = float(cell)
            except ValueError:
                item[column] = cell
        items.append(item)
    return items


def _stored(settings, table: str, row_id: int) -> dict[str, Any]:
    """Every stored column of the row and of the rows that hang off it (blobs included)."""
    db = Database.from_settings(settings)
    out: dict[str, Any] = {}
    try:
        with db.read() as s:
            for t in Base.metadata.sorted_tables:
                if t.name == table:
                    row = s.execute(select(t).where(t.c.id == row_id)).mappings().one()
                    out[t.name] = {k: v for k, v in row.items() if k not in _OWN}
                    continue
                fks = [
                    fk.parent
                    for fk in t.foreign_keys
                    if fk.column.table.name == table and fk.parent.primary_key
                ]
                if fks:
                    rows = s.execute(select(t).where(fks[0] == row_id)).mappings().all()
                    out[t.name] = [{k: v for k, v in r.items() if k != fks[0].name} for r in rows]
    finally:
        db.dispose()
    return out


@pytest.mark.parametrize(
    ("table", "rows_key", "text", "upload", "path"),
    [
        pytest.param("fleets", "buildings", fleet_csv(5), upload_fleet, "/api/fleets", id="fleet"),
        pytest.param(
            "profiles", "points", profile_csv(), upload_profile, "/api/profiles", id="profile"
        ),
    ],
)
def test_a_json_upload_stores_bit_identical_data_to_the_equivalent_csv(
    settings, client, table, rows_key, text, upload, path
):
    by_csv = upload(client, text)
    by_json = client.post(path, json={"name": "json", rows_key: _items(text)})
    assert by_csv.status_code == 201, by_csv.text
    assert by_json.status_code == 201, by_json.text
    stored_csv = _stored(settings, table, by_csv.json()["id"])
    stored_json = _stored(settings, table, by_json.json()["id"])
    assert sum(1 for v in stored_csv.values() if v) >= 2  # the row and its buildings/points
    assert stored_json == stored_csv


@pytest.mark.parametrize(
    ("cell", "needle"),
    [
        pytest.param("abc", "'abc' is not a number", id="text"),
        pytest.param(True, "True is not a number", id="bool"),
        pytest.param([1], "got a JSON array", id="array"),
        pytest.param("1\n2", "line break", id="line-break"),
    ],
)
def test_a_bad_json_cell_names_its_row_and_column(client, cell, needle):
    items = _items(fleet_csv(4))
    items[2]["cop"] = cell
    r = client.post("/api/fleets", json={"name": "bad", "buildings": items})
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["error"] == "InvalidFleetError"
    assert body["file"] == "request body (JSON)"
    assert body["row"] == 3
    assert needle in body["detail"]
    if needle != "line break":  # a line break is a row's problem, not a cell's
        assert body["column"] == "cop"
    assert client.get("/api/fleets").json() == []


def test_a_blank_json_row_between_rows_is_refused_and_blank_rows_at_the_end_dropped(client):
    items = _items(fleet_csv(3))
    trailing = client.post("/api/fleets", json={"name": "t", "buildings": [*items, {}, {}]})
    assert trailing.status_code == 201, trailing.text
    assert trailing.json()["buildings"] == 3
    between = client.post(
        "/api/fleets", json={"name": "b", "buildings": [items[0], {}, *items[1:]]}
    )
    assert between.status_code == 422
    assert between.json()["row"] == 2 and "empty row between data rows" in between.json()["detail"]
