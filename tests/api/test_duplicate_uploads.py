"""Uploading content that is already stored says which fleet or profile has it
(``duplicate_of`` in the 201 answer, with a message); new content says nothing, and another
organisation's fleets and profiles are never named."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from service_support import bearer, create_key, fleet_csv, profile_csv, upload_fleet


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_a_second_upload_of_the_same_fleet_names_the_first(settings, client) -> None:
    first = upload_fleet(client, fleet_csv(4), name="homes").json()
    assert first["duplicate_of"] is None
    second = upload_fleet(client, fleet_csv(4), name="homes again")
    assert second.status_code == 201
    same = second.json()["duplicate_of"]
    assert (same["id"], same["name"]) == (first["id"], "homes")
    assert f"fleet {first['id']} ('homes') has the same content" in same["message"]
    assert upload_fleet(client, fleet_csv(5)).json()["duplicate_of"] is None
    # the list and the fleet itself do not carry it: it is what the upload found
    assert client.get(f"/api/fleets/{second.json()['id']}").json()["duplicate_of"] is None
    other = TestClient(client.app, headers=bearer(create_key(
        settings, email="boss@other.example", org="Other")))
    assert upload_fleet(other, fleet_csv(4)).json()["duplicate_of"] is None


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_a_second_upload_of_the_same_profile_names_the_first(client) -> None:
    def up(name: str, days: int = 1):
        return client.post("/api/profiles", data={"name": name}, files={
            "file": ("p.csv", profile_csv(days=days), "text/csv")}).json()

    first = up("july")
    assert first["duplicate_of"] is None
    same = up("july again")["duplicate_of"]
    assert (same["id"], same["name"]) == (first["id"], "july")
    assert "profile" in same["message"] and "same content" in same["message"]
    assert up("two days", days=2)["duplicate_of"] is None
