"""Building ids that a spreadsheet would run as a formula, or a page would render as
markup, are refused at upload (CSV and JSON) with a 422 naming file, row and column, and
nothing is stored."""

from __future__ import annotations

import csv
import io

import pytest

from dpflex.core.fleet import FLEET_NUMERIC_COLUMNS
from payloads import UNSAFE_BUILDING_IDS
from service_support import fleet_csv, small_fleet, upload_fleet

UNSAFE_IDS = [pytest.param(v, id=k) for k, v in UNSAFE_BUILDING_IDS.items()]
ROW = 3  # the 1-based data row that gets the unsafe id


def _csv_with_id(building_id: str, n: int = 4) -> str:
    rows = list(csv.reader(io.StringIO(fleet_csv(n))))
    rows[ROW][rows[0].index("building_id")] = building_id
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerows(rows)
    return out.getvalue()


def _json_with_id(building_id: str, n: int = 4) -> list[dict[str, object]]:
    fleet = small_fleet(n)
    items: list[dict[str, object]] = [
        {"building_id": bid, **{c: float(getattr(fleet, c)[j]) for c in FLEET_NUMERIC_COLUMNS}}
        for j, bid in enumerate(fleet.building_id)]
    items[ROW - 1]["building_id"] = building_id
    return items


def _assert_refused(r, file: str) -> None:
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["error"] == "InvalidFleetError"
    assert (body["file"], body["row"], body["column"]) == (file, ROW, "building_id")
    assert "not allowed" in body["detail"]


@pytest.mark.parametrize("building_id", UNSAFE_IDS)
def test_a_csv_upload_with_an_unsafe_building_id_is_refused_and_nothing_stored(
        client, building_id):
    text = _csv_with_id(building_id)
    assert list(csv.reader(io.StringIO(text)))[ROW][0] == building_id  # the CSV holds it
    _assert_refused(upload_fleet(client, text, file_name="homes.csv"), "homes.csv")
    assert client.get("/api/fleets").json() == []


@pytest.mark.parametrize("building_id", UNSAFE_IDS)
def test_a_json_upload_with_an_unsafe_building_id_is_refused_and_nothing_stored(
        client, building_id):
    r = client.post("/api/fleets", json={"name": "j", "buildings": _json_with_id(building_id)})
    _assert_refused(r, "request body (JSON)")
    assert client.get("/api/fleets").json() == []


def test_safe_ids_are_stored_and_exported_as_they_came(client):
    text = _csv_with_id("Haus-7.b_2")
    r = upload_fleet(client, text)
    assert r.status_code == 201, r.text
    assert client.get(f"/api/fleets/{r.json()['id']}/buildings.csv").text == text


def test_the_openapi_schema_states_the_building_id_rule(client):
    schema = client.get("/openapi.json").json()
    body = schema["paths"]["/api/fleets"]["post"]["requestBody"]["content"]
    building = body["application/json"]["schema"]["properties"]["buildings"]["items"]
    assert building["properties"]["building_id"]["maxLength"] == 64
    assert building["properties"]["building_id"]["pattern"] == r"^\w[\w.-]*$"
