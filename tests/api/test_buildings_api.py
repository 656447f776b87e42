"""The fleet's buildings table (paged); a run's band excursions per building (when, by
how much) and one building's trace, checked against the run's buildings.csv; private to
the run's organisation."""

from __future__ import annotations

import csv
import io

import pytest
from fastapi.testclient import TestClient

from dpflex.core.fleet import FLEET_NUMERIC_COLUMNS
from service_support import (
    bearer,
    create_key,
    fleet_csv,
    profile_csv,
    run_body,
    upload_fleet,
    upload_profile,
    wait_for_status,
)

HOT_START_C = 3.0  # b0002 starts this far above its band


def _hot_fleet_csv() -> str:
    rows = list(csv.DictReader(io.StringIO(fleet_csv(3))))
    rows[1]["temp_initial_c"] = repr(float(rows[1]["temp_max_c"]) + HOT_START_C)
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return out.getvalue()


@pytest.fixture
def done_run(client):
    text = _hot_fleet_csv()
    fleet = upload_fleet(client, text).json()
    profile = upload_profile(client, profile_csv(3)).json()
    run = client.post("/api/runs", json=run_body(fleet["id"], profile["id"], steps=6)).json()
    assert wait_for_status(client, run["id"])["status"] == "succeeded"
    long = list(
        csv.DictReader(io.StringIO(client.get(f"/api/runs/{run['id']}/buildings.csv").text))
    )
    band = {
        r["building_id"]: (float(r["temp_min_c"]), float(r["temp_max_c"]))
        for r in csv.DictReader(io.StringIO(text))
    }
    return run["id"], fleet["id"], long, band


def test_the_buildings_table_pages_through_the_fleet_with_units(client):
    text = fleet_csv(7)
    fleet_id = upload_fleet(client, text).json()["id"]
    expected = list(csv.DictReader(io.StringIO(text)))
    r = client.get(f"/api/fleets/{fleet_id}/buildings?limit=3&offset=2")
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["total"] == 7 and body["limit"] == 3 and body["offset"] == 2
    assert [b["building_id"] for b in body["buildings"]] == ["b0003", "b0004", "b0005"]
    for got, want in zip(body["buildings"], expected[2:5], strict=True):
        for c in FLEET_NUMERIC_COLUMNS:
            assert got[c] == pytest.approx(float(want[c]), rel=1e-12), c
    assert body["units"]["thermal_resistance_c_per_kw"] == "°C/kW"
    assert body["units"]["hvac_power_kw"] == "kW"
    assert client.get(f"/api/fleets/{fleet_id}/buildings?offset=7").json()["buildings"] == []
    for bad in ("limit=0", "limit=1001", "offset=-1", "limit=x"):
        assert client.get(f"/api/fleets/{fleet_id}/buildings?{bad}").status_code == 422


def test_violations_say_which_buildings_left_the_band_when_and_by_how_much(client, done_run):
    run_id, _, long, band = done_run
    r = client.get(f"/api/runs/{run_id}/violations?show=all")
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["t_step_h"] == pytest.approx(1.0) and body["steps"] == 6
    # the same figures computed here from buildings.csv, one sample per step
    expected = {}
    for bid, (lo, hi) in band.items():
        samples = [
            (row["timestamp"], float(row["temp_indoor_c"]))
            for row in long
            if row["building_id"] == bid
        ]
        above = [max(t - hi, 0.0) for _, t in samples]
        below = [max(lo - t, 0.0) for _, t in samples]
        out = [ts for (ts, _), a, b in zip(samples, above, below, strict=True) if a or b]
        expected[bid] = {
            "steps_outside": len(out),
            "first_outside": out[0] if out else None,
            "last_outside": out[-1] if out else None,
            "max_above_c": max(above),
            "max_below_c": max(below),
            "violation_degh": sum(above) + sum(below),
        }
    rows = {row["building_id"]: row for row in body["rows"]}
    assert set(rows) == set(band)
    for bid, want in expected.items():
        for key, value in want.items():
            assert rows[bid][key] == (
                pytest.approx(value, abs=1e-9) if isinstance(value, float) else value
            ), (bid, key)
    # b0002 started HOT_START_C above its band: outside from the first step
    hot = rows["b0002"]
    assert hot["first_outside"] == long[0]["timestamp"]
    assert hot["max_above_c"] >= HOT_START_C - 1e-9
    assert hot["violation_degh"] >= HOT_START_C * 1.0 - 1e-9
    assert body["buildings_outside"] == sum(1 for w in expected.values() if w["steps_outside"])
    # worst first; "outside" (the default) leaves out the buildings that never left
    assert body["rows"][0]["building_id"] == max(
        expected, key=lambda b: expected[b]["violation_degh"]
    )
    outside = client.get(f"/api/runs/{run_id}/violations").json()
    assert [x["building_id"] for x in outside["rows"]] == [
        x["building_id"] for x in body["rows"] if x["steps_outside"]
    ]
    assert outside["total"] == body["buildings_outside"]
    paged = client.get(f"/api/runs/{run_id}/violations?show=all&limit=1&offset=1").json()
    assert paged["rows"] == body["rows"][1:2] and paged["total"] == 3
    assert client.get(f"/api/runs/{run_id}/violations?show=some").status_code == 422


def test_one_buildings_trace_is_its_temperature_band_and_hvac(client, done_run):
    run_id, _, long, band = done_run
    r = client.get(f"/api/runs/{run_id}/buildings/b0002/trace")
    assert r.status_code == 200, r.text
    body = r.json()
    mine = [row for row in long if row["building_id"] == "b0002"]
    assert body["timestamp"] == [row["timestamp"] for row in mine]
    assert body["temp_indoor_c"] == pytest.approx(
        [float(row["temp_indoor_c"]) for row in mine], abs=1e-9
    )
    assert body["hvac_on"] == [int(row["hvac_on"]) for row in mine]
    assert (body["temp_min_c"], body["temp_max_c"]) == pytest.approx(band["b0002"])
    names = [t["name"] for t in body["figure"]["data"]]
    assert "indoor temperature" in names and "HVAC on (1) / off (0)" in names
    assert client.get(f"/api/runs/{run_id}/buildings/b9999/trace").status_code == 404
    assert client.get(f"/api/runs/{run_id}/buildings/b%20x/trace").status_code == 422


def test_after_the_fleet_is_deleted_the_trace_has_no_band_and_violations_409(client, done_run):
    run_id, fleet_id, _, _ = done_run
    assert client.delete(f"/api/fleets/{fleet_id}").status_code == 204
    assert client.get(f"/api/runs/{run_id}/violations").status_code == 409
    body = client.get(f"/api/runs/{run_id}/buildings/b0001/trace").json()
    assert body["temp_min_c"] is None and len(body["temp_indoor_c"]) == 6


def test_a_run_not_succeeded_has_no_building_record(idle_client):
    fleet_id = upload_fleet(idle_client, fleet_csv(3)).json()["id"]
    profile_id = upload_profile(idle_client, profile_csv(3)).json()["id"]
    run = idle_client.post("/api/runs", json=run_body(fleet_id, profile_id, steps=3)).json()
    assert idle_client.get(f"/api/runs/{run['id']}/violations").status_code == 409
    assert idle_client.get(f"/api/runs/{run['id']}/buildings/b0001/trace").status_code == 409


def test_another_organisation_sees_none_of_it(client, done_run, settings):
    run_id, fleet_id, _, _ = done_run
    other = create_key(settings, email="b@example.org", org="Other")
    with TestClient(client.app, headers=bearer(other)) as c:
        for url in (
            f"/api/runs/{run_id}/violations",
            f"/api/runs/{run_id}/buildings/b0001/trace",
            f"/api/fleets/{fleet_id}/buildings",
            f"/api/runs/{run_id}/live",
        ):
            assert c.get(url).status_code == 404, url
    with TestClient(client.app) as anonymous:
        assert anonymous.get(f"/api/runs/{run_id}/violations").status_code == 401
