"""POST/GET/DELETE /api/fleets: uploads (CSV and JSON), exports, every bad input -> 4xx
naming file, row and column, and nothing stored from a rejected request."""

from __future__ import annotations

import csv
import io
import json
import math

import pytest

from dpflex.core.fleet import FLEET_COLUMNS, FLEET_NUMERIC_COLUMNS
from dpflex.io.fleet_csv import read_fleet_csv
from service_support import fleet_csv, run_body, small_fleet, upload_fleet, upload_profile


def _rows(text: str) -> list[list[str]]:
    return list(csv.reader(io.StringIO(text)))


def _edit(text: str, row: int, column: str, value: str) -> str:
    rows = _rows(text)
    rows[row][rows[0].index(column)] = value
    return "\n".join(",".join(r) for r in rows) + "\n"


def _assert_nothing_stored(client) -> None:
    assert client.get("/api/fleets").json() == []


def test_it_stores_a_fleet_csv_and_serves_it_back_identically(client):
    text = fleet_csv(6)
    r = upload_fleet(client, text, name="six homes")
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["name"] == "six homes" and body["buildings"] == 6
    assert body["file_name"] == "fleet.csv"
    assert body["hvac_power_total_kw"] == pytest.approx(float(small_fleet(6).hvac_power_kw.sum()))
    assert client.get(f"/api/fleets/{body['id']}").json() == body
    assert [f["id"] for f in client.get("/api/fleets").json()] == [body["id"]]
    exported = client.get(f"/api/fleets/{body['id']}/buildings.csv")
    assert exported.status_code == 200
    assert exported.headers["content-type"].startswith("text/csv")
    assert exported.text == text


def test_a_json_upload_is_the_same_fleet_as_the_csv_upload(client):
    fleet = small_fleet(5)
    buildings = [
        {"building_id": bid, **{c: float(getattr(fleet, c)[j]) for c in FLEET_NUMERIC_COLUMNS}}
        for j, bid in enumerate(fleet.building_id)
    ]
    r = client.post("/api/fleets", json={"name": "json fleet", "buildings": buildings})
    assert r.status_code == 201, r.text
    assert r.json()["buildings"] == 5
    assert client.get(f"/api/fleets/{r.json()['id']}/buildings.csv").text == fleet_csv(5)


def test_the_name_defaults_to_the_file_name(client):
    r = client.post("/api/fleets", files={"file": ("homes.csv", fleet_csv(2), "text/csv")})
    assert r.status_code == 201
    assert r.json()["name"] == "homes.csv"


GOOD = fleet_csv(4)
HEADER = ",".join(FLEET_COLUMNS)


@pytest.mark.parametrize(
    ("content", "row", "column", "needle"),
    [
        pytest.param(GOOD.replace("temp_initial_c", "temp_start_c"), 0, "temp_initial_c",
                     "missing column", id="missing-column"),
        pytest.param(_edit(GOOD, 2, "cop", "abc"), 2, "cop", "not a number", id="non-numeric"),
        pytest.param(_edit(GOOD, 3, "hvac_power_kw", "NaN"), 3, "hvac_power_kw",
                     "not a finite number", id="nan"),
        pytest.param(_edit(GOOD, 1, "thermal_resistance_c_per_kw", "inf"), 1,
                     "thermal_resistance_c_per_kw", "not a finite number", id="inf"),
        pytest.param(_edit(GOOD, 4, "building_id", "b0001"), 4, "building_id", "used twice",
                     id="duplicate-id"),
        pytest.param(_edit(GOOD, 2, "cop", "-2"), 2, "cop", "out of range", id="out-of-range"),
        pytest.param(_edit(GOOD, 3, "temp_initial_c", "1e308"), 3, "temp_initial_c",
                     "out of range", id="temp-initial-1e308"),
        pytest.param(_edit(GOOD, 2, "hvac_power_kw", "1e6"), 2, "hvac_power_kw",
                     "out of range", id="hvac-power-1e6"),
        pytest.param(HEADER + "\n", None, None, "no data rows", id="header-only"),
    ],
)
def test_it_rejects_a_bad_fleet_csv_naming_row_and_column(client, content, row, column,
                                                          needle):
    r = upload_fleet(client, content, file_name="bad.csv")
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["error"] == "InvalidFleetError"
    assert body["file"] == "bad.csv"
    assert body["row"] == row and body["column"] == column
    assert needle in body["detail"]
    _assert_nothing_stored(client)


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        pytest.param(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00", "binary", id="binary-garbage"),
        pytest.param(b"PK\x03\x04\x14\x00\x06\x00", "ZIP", id="xlsx"),
        pytest.param(GOOD.replace("b0002", "b\u00e9002").encode("latin-1"), "not UTF-8",
                     id="latin-1"),
        pytest.param(GOOD.encode("utf-16"), "UTF-16", id="utf-16"),
        pytest.param(b"", "empty", id="empty"),
    ],
)
def test_it_rejects_files_that_are_not_utf8_csv_text(client, content, needle):
    r = upload_fleet(client, content, file_name="weird.csv")
    assert r.status_code == 422, r.text
    assert r.json()["error"] == "InvalidFleetError"
    assert r.json()["file"] == "weird.csv"
    assert needle in r.json()["detail"]
    _assert_nothing_stored(client)


def _json_buildings(n: int = 3) -> list[dict]:
    fleet = small_fleet(n)
    return [{"building_id": bid, **{c: float(getattr(fleet, c)[j])
                                    for c in FLEET_NUMERIC_COLUMNS}}
            for j, bid in enumerate(fleet.building_id)]


def _with(items, index, key, value):
    items[index][key] = value
    return items


@pytest.mark.parametrize(
    ("buildings", "row", "column", "needle"),
    [
        pytest.param(_with(_json_buildings(), 1, "cop", "x"), 2, "cop", "not a number",
                     id="non-numeric"),
        pytest.param(_with(_json_buildings(), 2, "cop", None), 3, "cop", "empty", id="null"),
        pytest.param(_with(_json_buildings(), 0, "cop", [1]), 1, "cop", "array", id="array"),
        pytest.param(_with(_json_buildings(), 0, "cop", True), 1, "cop", "not a number",
                     id="bool"),
        pytest.param(_with(_json_buildings(), 2, "building_id", "b0001"), 3, "building_id",
                     "used twice", id="duplicate-id"),
        pytest.param([{k: v for k, v in b.items() if k != "cop"} for b in _json_buildings()],
                     0, "cop", "missing column", id="missing-key"),
        pytest.param([], None, None, "no data rows", id="empty-list"),
    ],
)
def test_it_rejects_bad_json_buildings_naming_row_and_column(client, buildings, row, column,
                                                             needle):
    r = client.post("/api/fleets", json={"name": "j", "buildings": buildings})
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["error"] == "InvalidFleetError"
    assert body["row"] == row and body["column"] == column
    assert needle in body["detail"]
    _assert_nothing_stored(client)


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity"])
def test_it_rejects_non_finite_json_numbers(client, token):
    buildings = _json_buildings(2)
    buildings[1]["cop"] = "TOKEN"
    text = json.dumps({"name": "j", "buildings": buildings}).replace('"TOKEN"', token)
    r = client.post("/api/fleets", content=text, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert (r.json()["row"], r.json()["column"]) == (2, "cop")
    assert "finite" in r.json()["detail"]
    _assert_nothing_stored(client)


@pytest.mark.parametrize(
    ("content", "needle"),
    [(b"{not json", "not valid JSON"), (b"[1, 2]", "JSON object"),
     (b'{"name": "x"}', "no 'buildings'"), (b'{"buildings": 3}', "list of objects")],
)
def test_it_rejects_malformed_json_bodies(client, content, needle):
    r = client.post("/api/fleets", content=content, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert needle in r.json()["detail"]
    _assert_nothing_stored(client)


def test_it_rejects_a_form_without_a_file_and_other_content_types(client):
    r = client.post("/api/fleets", data={"name": "no file"},
                    files={"other": ("x.txt", b"x", "text/plain")})
    assert r.status_code == 422 and r.json()["field"] == "file"
    r = client.post("/api/fleets", content=GOOD, headers={"content-type": "text/csv"})
    assert r.status_code == 415 and r.json()["error"] == "UnsupportedMediaTypeError"
    r = upload_fleet(client, GOOD, name="x" * 201)
    assert r.status_code == 422 and r.json()["field"] == "name"
    _assert_nothing_stored(client)


def test_unknown_ids_are_404(client):
    for path in ("/api/fleets/999", "/api/fleets/999/buildings.csv"):
        r = client.get(path)
        assert r.status_code == 404
        assert r.json()["error"] == "NotFoundError" and "fleet 999" in r.json()["detail"]
    assert client.delete("/api/fleets/999").status_code == 404
    assert client.get("/api/fleets/abc").status_code == 422


def test_delete_removes_the_fleet_and_never_reuses_its_id(client):
    first = upload_fleet(client, GOOD).json()["id"]
    assert client.delete(f"/api/fleets/{first}").status_code == 204
    assert client.get(f"/api/fleets/{first}").status_code == 404
    second = upload_fleet(client, GOOD).json()["id"]
    assert second != first


def test_deleting_a_fleet_used_by_a_queued_or_running_run_is_409(idle_client, settings):
    client = idle_client
    fleet_id = upload_fleet(client, fleet_csv(3)).json()["id"]
    profile_id = upload_profile(client, _profile()).json()["id"]
    run = client.post("/api/runs", json=run_body(fleet_id, profile_id)).json()
    r = client.delete(f"/api/fleets/{fleet_id}")
    assert r.status_code == 409, r.text
    assert r.json()["error"] == "ConflictError" and str(run["id"]) in r.json()["detail"]
    # a running run (claimed by a worker) blocks deletion too
    from dpflex.storage import runs as run_repo
    from dpflex.storage.clock import utcnow
    from dpflex.storage.database import Database

    db = Database.from_settings(settings)
    with db.write() as session:
        assert run_repo.claim_run(session=session, run_id=run["id"], owner="test:1:x",
                                  now=utcnow(), lease_s=60)
    db.dispose()
    assert client.get(f"/api/runs/{run['id']}").json()["status"] == "running"
    assert client.delete(f"/api/fleets/{fleet_id}").status_code == 409
    assert client.delete(f"/api/profiles/{profile_id}").status_code == 409
    assert client.get(f"/api/fleets/{fleet_id}").status_code == 200


def test_fleet_values_survive_storage_bit_for_bit(client):
    text = fleet_csv(7, seed=11)
    fleet_id = upload_fleet(client, text).json()["id"]
    back = read_fleet_csv(client.get(f"/api/fleets/{fleet_id}/buildings.csv").content)
    original = read_fleet_csv(text.encode())
    for col in FLEET_NUMERIC_COLUMNS:
        assert all(math.copysign(1, a) == math.copysign(1, b) and a == b
                   for a, b in zip(getattr(back, col), getattr(original, col), strict=True))


def _profile() -> str:
    from service_support import profile_csv

    return profile_csv()


def test_json_buildings_may_give_the_compressor_columns_and_the_table_shows_them(client):
    buildings = _json_buildings(3)
    buildings[0] |= {"min_on_minutes": 20, "min_off_minutes": 10, "hvac_on_initial": 1,
                     "spell_initial_minutes": 5}
    buildings[1] |= {"min_on_minutes": None}  # null: not given
    r = client.post("/api/fleets", json={"name": "compressors", "buildings": buildings})
    assert r.status_code == 201, r.text
    page = client.get(f"/api/fleets/{r.json()['id']}/buildings").json()
    first, second = page["buildings"][:2]
    assert (first["min_on_minutes"], first["min_off_minutes"], first["hvac_on_initial"],
            first["spell_initial_minutes"]) == (20.0, 10.0, 1.0, 5.0)
    assert second["min_on_minutes"] is None and second["hvac_on_initial"] is None
    assert page["units"]["min_on_minutes"] == "min"
    back = read_fleet_csv(client.get(f"/api/fleets/{r.json()['id']}/buildings.csv").content,
                          file_name="x.csv")
    assert back.min_on_minutes[0] == 20.0 and math.isnan(back.min_on_minutes[1])


def test_an_out_of_range_minimum_is_422_naming_row_and_column_and_nothing_is_stored(client):
    buildings = _with(_json_buildings(3), 2, "min_off_minutes", 500)
    r = client.post("/api/fleets", json={"name": "bad", "buildings": buildings})
    assert r.status_code == 422, r.text
    assert (r.json()["row"], r.json()["column"]) == (3, "min_off_minutes")
    _assert_nothing_stored(client)
