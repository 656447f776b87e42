"""The public release page is rendered from an autoescaping template: a PV source named
with HTML (an admin's free text, shown to anyone with the link) is shown as text, never
as markup, and the embedded figure can never close its script element."""

from __future__ import annotations

import html
import json

from release_support import set_budget, succeeded_run, upload_inputs
from service_support import profile_csv

HOSTILE = """<script>alert("x")</script><img src=x onerror=alert(1)> & 'quoted'"""
"""A source name that would run script if the page wrote it as markup."""


def test_a_hostile_source_name_is_escaped_on_the_public_page(client):
    fleet_id, _ = upload_inputs(client)
    source = client.post("/api/pv-sources", json={"name": HOSTILE, "sensitivity_kw": 3.0})
    assert source.status_code == 201, source.text
    profile = client.post("/api/profiles", data={"name": "hostile site",
                                                 "pv_source_id": str(source.json()["id"])},
                          files={"file": ("p.csv", profile_csv(4), "text/csv")})
    assert profile.status_code == 201, profile.text
    run_id = succeeded_run(client, fleet_id, profile.json()["id"])
    set_budget(client, 1000.0)
    made = client.post(f"/api/runs/{run_id}/releases")
    assert made.status_code == 201, made.text
    path = "/" + made.json()["url"].split("://", 1)[1].split("/", 1)[1]

    page = client.get(path, headers={"Authorization": ""})
    assert page.status_code == 200
    text = page.text
    assert "<script>alert" not in text and "<img" not in text
    facts = text.split('<table id="release-facts">', 1)[1].split("</table>", 1)[0]
    cell = facts.split('<th scope="row">PV source</th><td>', 1)[1].split("</td>", 1)[0]
    assert "<" not in cell and ">" not in cell and '"' not in cell and "'" not in cell
    assert html.unescape(cell) == HOSTILE  # shown as the name it is
    # the figure's JSON holds no "<" that could end its <script> element, and parses back
    embedded = text.split('id="release-figure">', 1)[1].split("</script>", 1)[0]
    assert "<" not in embedded
    assert json.loads(embedded)["data"][0]["name"] == "released reference P_NetPV"
    # the JSON export says the name as it is
    doc = client.get(f"{path}.json", headers={"Authorization": ""}).json()
    assert doc["privacy"]["pv_source"] == HOSTILE


def test_a_wrong_link_gets_the_same_escaped_not_found_page(client):
    page = client.get("/public/releases/" + "A" * 43, headers={"Accept": "text/html"})
    assert page.status_code == 404
    assert "No such release" in page.text and 'id="release-not-found"' in page.text
    assert "the link is wrong, or it was revoked" in page.text
