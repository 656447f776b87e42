"""POST/GET/DELETE /api/profiles: uploads, exports, bad inputs -> 422 naming row and column."""

from __future__ import annotations

import csv
import io

import pytest

from service_support import profile_csv, small_profile, upload_profile

GOOD = profile_csv()


def _edit(text: str, row: int, column: str, value: str) -> str:
    rows = list(csv.reader(io.StringIO(text)))
    rows[row][rows[0].index(column)] = value
    return "\n".join(",".join(r) for r in rows) + "\n"


def _drop_row(text: str, row: int) -> str:
    lines = text.splitlines()
    del lines[row]
    return "\n".join(lines) + "\n"


def test_it_stores_a_profile_and_serves_it_back_identically(client):
    r = upload_profile(client, GOOD, name="july")
    assert r.status_code == 201, r.text
    body = r.json()
    profile = small_profile()
    assert body["name"] == "july"
    assert body["steps"] == profile.steps == 24
    assert body["step_minutes"] == 60.0
    assert body["start"] == profile.timestamp[0].isoformat()
    assert client.get(f"/api/profiles/{body['id']}").json() == body
    assert [p["id"] for p in client.get("/api/profiles").json()] == [body["id"]]
    exported = client.get(f"/api/profiles/{body['id']}.csv")
    assert exported.status_code == 200 and exported.headers["content-type"].startswith("text/csv")
    assert exported.text == GOOD


def test_a_json_profile_equals_the_csv_profile_and_negative_pv_is_counted(client):
    rows = list(csv.DictReader(io.StringIO(GOOD)))
    points = [{"timestamp": r["timestamp"], "pv_kw": float(r["pv_kw"]),
               "temp_outdoor_c": float(r["temp_outdoor_c"]), "ghi_w_m2": float(r["ghi_w_m2"])}
              for r in rows]
    points[0]["pv_kw"] = -0.5
    r = client.post("/api/profiles", json={"name": "json", "points": points})
    assert r.status_code == 201, r.text
    assert r.json()["negative_pv_clipped"] == 1
    assert client.get(f"/api/profiles/{r.json()['id']}.csv").text == GOOD


@pytest.mark.parametrize(
    ("content", "row", "column", "needle"),
    [
        pytest.param(GOOD.replace("ghi_w_m2", "ghi"), 0, "ghi_w_m2", "missing column",
                     id="missing-column"),
        pytest.param(_edit(GOOD, 3, "pv_kw", "lots"), 3, "pv_kw", "not a number",
                     id="non-numeric"),
        pytest.param(_edit(GOOD, 4, "temp_outdoor_c", "nan"), 4, "temp_outdoor_c",
                     "not a finite number", id="nan"),
        pytest.param(_edit(GOOD, 5, "ghi_w_m2", "-inf"), 5, "ghi_w_m2", "not a finite number",
                     id="inf"),
        pytest.param(_edit(GOOD, 2, "timestamp", "2016-07-11T01:00:00"), 2, "timestamp",
                     "no UTC offset", id="timestamp-without-offset"),
        pytest.param(_edit(GOOD, 2, "timestamp", "11/07/2016 01:00"), 2, "timestamp",
                     "not an ISO 8601", id="timestamp-not-iso"),
        pytest.param(_drop_row(GOOD, 6), 6, "timestamp", "gap", id="timestamp-gap"),
        pytest.param(_edit(GOOD, 3, "timestamp", "2016-07-11T01:00:00-05:00"), 3, "timestamp",
                     "not after", id="duplicate-timestamp"),
        # physical ranges (docs/formats.md, Physical ranges)
        pytest.param(_edit(GOOD, 4, "temp_outdoor_c", "1e308"), 4, "temp_outdoor_c",
                     "out of range", id="temp-outdoor-1e308"),
        pytest.param(_edit(GOOD, 5, "pv_kw", "1e308"), 5, "pv_kw", "out of range",
                     id="pv-1e308"),
        pytest.param(_edit(GOOD, 5, "ghi_w_m2", "2000.5"), 5, "ghi_w_m2", "out of range",
                     id="ghi-above-2000"),
        pytest.param(_edit(GOOD, 2, "timestamp", "2016-07-11T00:00:00.000001-05:00"), 2,
                     "timestamp", "step length 1e-06 s", id="step-1us"),
        pytest.param(_edit(GOOD, 2, "timestamp", "2017-07-11T00:00:00-05:00"), 2,
                     "timestamp", "step length 8760 h", id="step-1-year"),
    ],
)
def test_it_rejects_a_bad_profile_naming_row_and_column(client, content, row, column, needle):
    r = upload_profile(client, content, file_name="weather.csv")
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["error"] == "InvalidProfileError" and body["file"] == "weather.csv"
    assert body["row"] == row and body["column"] == column
    assert needle in body["detail"]
    assert client.get("/api/profiles").json() == []


@pytest.mark.parametrize(
    ("content", "needle"),
    [(b"\x00\x01\x02\xff" * 16, "binary"),
     (GOOD.replace("timestamp", "tim\u00e9stamp").encode("cp1252"), "not UTF-8")],
    ids=["binary-garbage", "cp1252"],
)
def test_it_rejects_binary_and_non_utf8_profiles(client, content, needle):
    r = upload_profile(client, content)
    assert r.status_code == 422 and needle in r.json()["detail"], r.text
    assert client.get("/api/profiles").json() == []


def test_unknown_profile_ids_are_404(client):
    for path in ("/api/profiles/12345", "/api/profiles/12345.csv"):
        r = client.get(path)
        assert r.status_code == 404 and "profile 12345" in r.json()["detail"]
    assert client.delete("/api/profiles/12345").status_code == 404


def test_delete_profile(client):
    pid = upload_profile(client, GOOD).json()["id"]
    assert client.delete(f"/api/profiles/{pid}").status_code == 204
    assert client.get(f"/api/profiles/{pid}").status_code == 404
