"""Releases: the public routes show the released columns only, a revoked link is 404
like an unknown one, a seeded run cannot be released, nothing of a source without its
sensitivity can be, the budget refuses the release that would exceed it and accepts the
one that fits exactly, a second release of the same run spends nothing, a re-upload
shares its source's ledger; the preview, the accounting preview, the ledger and the audit
say the same numbers."""

from __future__ import annotations

import csv
import io
import json

import pytest

from dpflex.io.release_export import PRIVACY_FIELDS
from dpflex.storage import audit as audit_repo
from dpflex.storage.database import Database
from release_support import (
    DELTA,
    EPSILON,
    EPSILON_PER_DAY,
    EPSILON_PER_DAY_BASIC,
    PRIVATE_NAMES,
    PROFILE_STEPS,
    SECRET_BUILDINGS,
    composed,
    set_budget,
    set_source_sensitivity,
    succeeded_run,
    upload_inputs,
)
from service_support import profile_csv, upload_profile


@pytest.fixture
def world(client):
    fleet_id, profile_id = upload_inputs(client)
    return {
        "fleet_id": fleet_id,
        "profile_id": profile_id,
        "run_id": succeeded_run(client, fleet_id, profile_id),
    }


def _release(client, run_id):
    return client.post(f"/api/runs/{run_id}/releases")


def _public(client, url, suffix=""):
    path = url.split("://", 1)[1].split("/", 1)[1]
    # no credentials at all: the token is the capability
    return client.get(f"/{path}{suffix}", headers={"Authorization": ""})


def test_the_public_routes_show_the_released_columns_only(client, world):
    set_budget(client, 100.0)
    r = _release(client, world["run_id"])
    assert r.status_code == 201, r.text
    made = r.json()
    assert set(made) >= {
        "id",
        "token",
        "url",
        "run_id",
        "profile_id",
        "pv_source",
        "epsilon_per_step",
        "epsilon_per_day_spent",
        "new_instants",
        "spend",
        "budget",
    }
    assert made["run_id"] == world["run_id"] and made["profile_id"] == world["profile_id"]
    assert made["epsilon_per_step"] == pytest.approx(EPSILON)
    assert made["epsilon_per_day_spent"] == pytest.approx(EPSILON_PER_DAY)
    assert EPSILON_PER_DAY < EPSILON_PER_DAY_BASIC
    assert made["pv_source"] == "Default" and made["new_instants"] == PROFILE_STEPS
    assert made["spend"]["epsilon_per_day_basic"] == pytest.approx(EPSILON_PER_DAY_BASIC)
    assert len(made["token"]) >= 43 and made["url"].endswith("/public/releases/" + made["token"])
    series = client.get(f"/api/runs/{world['run_id']}/timeseries.csv").text
    rows = list(csv.DictReader(io.StringIO(series)))

    doc = _public(client, made["url"], ".json")
    assert doc.status_code == 200
    body = doc.json()
    # the guarantee over longer horizons, the same noise every day (PLD <= basic)
    guarantee = body["privacy"]["guarantee"]
    for key, days in (("per_24h", 1), ("per_30d", 30), ("per_365d", 365)):
        g = guarantee[key]
        assert g["steps"] == days * PROFILE_STEPS
        assert g["epsilon_basic"] == pytest.approx(days * EPSILON_PER_DAY_BASIC)
        assert g["epsilon_pld"] <= g["epsilon_basic"]
    assert guarantee["per_24h"]["epsilon_pld"] == pytest.approx(EPSILON_PER_DAY, rel=1e-6)
    page = _public(client, made["url"], "").text
    assert "ε per 365 days (the same noise every day)" in page
    assert f"{guarantee['per_365d']['epsilon_pld']:.4g} (PLD at δ" in page
    assert set(body) == {
        "released_at",
        "steps",
        "t_step_h",
        "start",
        "end",
        "privacy",
        "scope",
        "columns",
        "data",
    }
    assert body["columns"] == ["timestamp", "step", "reference_kw"]
    assert set(body["data"]) == {"timestamp", "step", "reference_kw"}
    assert body["data"]["timestamp"] == [row["timestamp"] for row in rows]
    assert body["data"]["step"] == list(range(PROFILE_STEPS))
    assert body["data"]["reference_kw"] == pytest.approx(
        [float(row["reference_kw"]) for row in rows], rel=1e-11
    )
    assert set(body["privacy"]) == set(PRIVACY_FIELDS)
    assert body["privacy"]["pv_source"] == "Default"
    assert body["privacy"]["window_epsilon_pld"] == pytest.approx(EPSILON_PER_DAY)
    assert body["privacy"]["window_epsilon_basic"] == pytest.approx(EPSILON_PER_DAY_BASIC)
    assert body["privacy"]["epsilon_per_day"] == pytest.approx(EPSILON_PER_DAY)

    table = _public(client, made["url"], ".csv")
    assert table.status_code == 200 and table.headers["content-type"].startswith("text/csv")
    lines = list(csv.reader(io.StringIO(table.text)))
    assert lines[0] == ["timestamp", "step", "reference_kw"]
    assert [r[0] for r in lines[1:]] == [row["timestamp"] for row in rows]
    assert [float(r[2]) for r in lines[1:]] == pytest.approx(
        [float(row["reference_kw"]) for row in rows], rel=1e-11
    )

    page = _public(client, made["url"])
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert "<script>" not in page.text  # no inline script (CSP: script-src 'self')
    for fact in ("ε per step", "ε per hour", "ε per day", "ε whole series", "Laplace",
                 "PV source", "Default", "PLD at δ", "basic composition",
                 "Fullest 24 hours of the source"):
        assert fact in page.text, fact
    figure = json.loads(page.text.split('id="release-figure">', 1)[1].split("</script>")[0])
    assert [t["name"] for t in figure["data"]] == ["released reference P_NetPV"]

    for answer in (doc, table, page):
        assert answer.headers["x-robots-tag"].startswith("noindex")
        assert "no-cache" in answer.headers["cache-control"]
        assert answer.headers["referrer-policy"] == "no-referrer"
        assert "set-cookie" not in answer.headers
        text = answer.text
        for name in PRIVATE_NAMES:
            assert name not in text, (name, answer.headers["content-type"])
        for column in ("pv_kw", "noise_kw", "fleet_power_kw", "envelope_min_kw", "envelope_max_kw"):
            # values written with 12 significant digits (short ones may occur anywhere);
            # where pv_kw is 0 the reference is minus the noise, so those steps are left out
            values = {
                row[column] for row in rows if len(row[column]) >= 10 and float(row["pv_kw"]) != 0.0
            }
            assert values or column.startswith("envelope"), column
            assert not any(v in text for v in values), column
        again = client.get(
            answer.request.url.path, headers={"if-none-match": answer.headers["etag"]}
        )
        assert again.status_code == 304
    assert made["token"] not in json.dumps(client.get("/api/releases").json())


def test_a_revoked_link_answers_like_one_that_never_existed(client, world):
    set_budget(client, 100.0)
    made = _release(client, world["run_id"]).json()
    assert _public(client, made["url"]).status_code == 200
    assert client.delete(f"/api/releases/{made['id']}").status_code == 204
    unknown = made["url"][:-4] + ("aaaa" if not made["url"].endswith("aaaa") else "bbbb")
    answers = [_public(client, u, s) for u in (made["url"], unknown) for s in ("", ".json", ".csv")]
    answers.append(_public(client, made["url"].rsplit("/", 1)[0] + "/12", ""))
    assert {a.status_code for a in answers} == {404}
    assert len({a.text for a in answers}) == 1
    listed = client.get(f"/api/releases/{made['id']}").json()
    assert listed["active"] is False and listed["revoked_at"] is not None
    # the epsilon stays spent
    ledger = client.get(f"/api/profiles/{world['profile_id']}/ledger").json()
    assert ledger["epsilon_max_window"] == pytest.approx(EPSILON_PER_DAY)
    actions = [e["action"] for e in client.get("/api/audit").json()]
    assert "release" in actions and "release_revoked" in actions and "budget_changed" in actions


def test_a_browser_opening_a_revoked_or_wrong_link_gets_a_page_not_json(client, world):
    set_budget(client, 100.0)
    made = _release(client, world["run_id"]).json()
    path = "/" + made["url"].split("://", 1)[1].split("/", 1)[1]
    browser = {"Authorization": "", "Accept": "text/html,application/xhtml+xml,*/*;q=0.8"}
    assert client.get(path, headers=browser).status_code == 200
    assert client.delete(f"/api/releases/{made['id']}").status_code == 204
    unknown = path[:-4] + ("aaaa" if not path.endswith("aaaa") else "bbbb")
    short = path.rsplit("/", 1)[0] + "/12"
    pages = [client.get(p, headers=browser) for p in (path, unknown, short)]
    assert {a.status_code for a in pages} == {404}
    assert len({a.text for a in pages}) == 1  # revoked and never existed: one answer
    page = pages[0]
    assert page.headers["content-type"].startswith("text/html")
    assert "<h1>No such release</h1>" in page.text and "revoked" in page.text
    assert page.headers["x-robots-tag"].startswith("noindex")
    assert page.headers["cache-control"] == "no-store"
    assert made["token"] not in page.text
    # scripts asking for the data files keep the JSON error, even with a browser's Accept
    data = client.get(path + ".json", headers=browser)
    assert data.status_code == 404 and data.json()["error"] == "NotFoundError"


def test_a_seeded_run_cannot_be_released(client, world):
    set_budget(client, 100.0)
    seeded = succeeded_run(client, world["fleet_id"], world["profile_id"], seed=11)
    r = _release(client, seeded)
    assert r.status_code == 409 and "seed" in r.json()["detail"]
    assert "not private" in r.json()["detail"]
    preview = client.get(f"/api/runs/{seeded}/releases/preview").json()
    assert preview["releasable"] is False and "not private" in preview["reason"]
    assert client.get("/api/releases").json() == []


def test_nothing_is_released_until_the_budget_is_set(client, world):
    r = _release(client, world["run_id"])
    assert r.status_code == 409 and r.json()["error"] == "PrivacyBudgetNotSetError"
    preview = client.get(f"/api/runs/{world['run_id']}/releases/preview").json()
    assert preview["releasable"] is False and "no privacy budget" in preview["reason"]
    assert client.get("/api/organisation/privacy-budget").json()["set"] is False


def test_the_budget_accepts_the_release_that_fits_exactly_and_refuses_the_next(client, world):
    set_budget(client, composed(2))
    first = _release(client, world["run_id"])
    assert first.status_code == 201, first.text
    assert first.json()["budget"]["epsilon_remaining_after"] == pytest.approx(
        composed(2) - composed(1))
    second_run = succeeded_run(client, world["fleet_id"], world["profile_id"])
    preview = client.get(f"/api/runs/{second_run}/releases/preview").json()
    assert preview["releasable"] is True
    assert preview["budget"]["worst_window"]["epsilon_after"] == pytest.approx(composed(2))
    second = _release(client, second_run)  # fills the budget exactly
    assert second.status_code == 201, second.text
    assert second.json()["budget"]["epsilon_remaining_after"] == pytest.approx(0.0, abs=1e-9)
    assert second.json()["budget"]["none_remains"] is True
    third_run = succeeded_run(client, world["fleet_id"], world["profile_id"])
    third = _release(client, third_run)
    assert third.status_code == 409
    body = third.json()
    assert body["error"] == "PrivacyBudgetExceededError"
    assert body["budget"]["epsilon_spent"] == pytest.approx(composed(2))
    assert body["budget"]["epsilon_remaining"] == 0.0
    assert body["budget"]["window_start"].startswith("20")
    assert body["budget"]["window_start"] in body["detail"]
    assert "none remains" in body["detail"]
    assert len(client.get("/api/releases").json()) == 2  # nothing released by the refusal
    preview = client.get(f"/api/runs/{third_run}/releases/preview").json()
    assert preview["releasable"] is False and "none remains" in preview["reason"]
    # the same draw again spends nothing, so the full budget does not refuse it
    again = _release(client, world["run_id"])
    assert again.status_code == 201, again.text
    assert again.json()["new_instants"] == 0 and again.json()["spend"]["new_instants"] == 0
    assert "spends nothing" in again.json()["spend"]["message"]
    # a shorter run fits where the whole one does not once the budget is raised a bit
    set_budget(client, composed(1, steps=2 * PROFILE_STEPS + 4))
    short = succeeded_run(client, world["fleet_id"], world["profile_id"], steps=4)
    assert _release(client, short).status_code == 201
    other_short = succeeded_run(client, world["fleet_id"], world["profile_id"], steps=4)
    assert _release(client, other_short).status_code == 409


def test_a_reupload_of_the_same_data_shares_its_spent_budget(client, world):
    set_budget(client, EPSILON_PER_DAY)
    assert _release(client, world["run_id"]).status_code == 201
    again = upload_profile(client, profile_csv(4), name="the same data again", file_name="copy.csv")
    assert again.status_code == 201
    copy_id = again.json()["id"]
    run = succeeded_run(client, world["fleet_id"], copy_id)
    refused = _release(client, run)
    assert refused.status_code == 409, refused.text
    assert refused.json()["budget"]["epsilon_spent"] == pytest.approx(EPSILON_PER_DAY)
    ledger = client.get(f"/api/profiles/{copy_id}/ledger").json()
    assert len(ledger["releases"]) == 1 and ledger["epsilon_remaining_min"] == 0.0
    assert ledger["pv_source"]["name"] == "Default"
    # another file of the same instants is the same source's data: refused too
    other = upload_profile(client, profile_csv(5), name="other file, same instants")
    other_run = succeeded_run(client, world["fleet_id"], other.json()["id"])
    assert _release(client, other_run).status_code == 409
    # another source has its own ledger
    site = client.post("/api/pv-sources", json={"name": "Other site", "sensitivity_kw": 3.0})
    assert site.status_code == 201, site.text
    elsewhere = client.post("/api/profiles", data={"name": "elsewhere",
                                                   "pv_source_id": str(site.json()["id"])},
                            files={"file": ("p.csv", profile_csv(4), "text/csv")})
    assert elsewhere.status_code == 201 and elsewhere.json()["pv_source_id"] == site.json()["id"]
    elsewhere_run = succeeded_run(client, world["fleet_id"], elsewhere.json()["id"])
    assert _release(client, elsewhere_run).status_code == 201


def test_the_previews_the_ledger_and_the_audit_agree(client, world):
    set_budget(client, composed(3))
    body = {
        "privacy": {"epsilon": EPSILON},
        "steps": PROFILE_STEPS,
        "t_step_h": 1.0,
        "profile_id": world["profile_id"],
    }
    before = client.post("/api/privacy/accounting", json=body).json()["release"]
    assert before["releasable"] is True
    assert before["spend"]["epsilon_per_day_pld"] == pytest.approx(EPSILON_PER_DAY)
    assert before["budget"]["epsilon_remaining_after"] == pytest.approx(
        composed(3) - composed(1))
    made = _release(client, world["run_id"]).json()
    after = client.post("/api/privacy/accounting", json=body).json()["release"]
    assert after["budget"]["epsilon_remaining_after"] == pytest.approx(
        composed(3) - composed(2))
    assert after["pv_source"]["sensitivity_kw"] == 3.0
    seeded = client.post(
        "/api/privacy/accounting", json={**body, "privacy": {**body["privacy"], "seed": 3}}
    ).json()["release"]
    assert seeded["releasable"] is False and "seeded" in seeded["reason"]
    assert (
        client.post(
            "/api/privacy/accounting", json={**body, "steps": PROFILE_STEPS + 1}
        ).status_code
        == 422
    )
    no_profile = {key: v for key, v in body.items() if key != "profile_id"}
    missing = client.post("/api/privacy/accounting", json=no_profile)
    assert missing.status_code == 422 and missing.json()["field"] == "privacy.sensitivity_kw"
    no_profile["privacy"] = {**body["privacy"], "sensitivity_kw": 3.0}
    assert client.post("/api/privacy/accounting", json=no_profile).json()["release"] is None

    ledger = client.get(f"/api/profiles/{world['profile_id']}/ledger").json()
    assert ledger["epsilon_max_window"] == pytest.approx(EPSILON_PER_DAY)
    assert [r["id"] for r in ledger["releases"]] == [made["id"]]
    names = [t.get("name") for t in ledger["figure"]["data"]]
    assert "ε per 24-hour window" in names and any("budget" in (n or "") for n in names)
    assert sum(1 for t in ledger["figure"]["data"] if t.get("name", "").startswith("release ")) == 1

    audit = client.get(f"/api/releases/{made['id']}/audit").json()
    series = client.get(f"/api/runs/{world['run_id']}/timeseries.csv").text
    rows = list(csv.DictReader(io.StringIO(series)))
    departure = [float(r["reference_kw"]) - float(r["fleet_power_kw"]) for r in rows]
    rms = (sum(d * d for d in departure) / len(departure)) ** 0.5
    assert audit["figures"]["rms_departure_kw"] == pytest.approx(rms, rel=1e-9)
    assert "Only the released reference carries" in audit["scope"]
    assert len(audit["figure"]["data"]) == 3
    budget = client.get("/api/organisation/privacy-budget").json()
    assert budget["epsilon_per_day"] == pytest.approx(composed(3))
    assert budget["ledgers"][0]["releases"] == 1
    assert "24-hour window" in budget["explanation"]


def test_the_budget_patch_checks_its_values_and_is_audited(client, settings):
    for bad in (
        {"privacy_budget_epsilon_per_day": -1},
        {"privacy_budget_epsilon_per_day": 0},
        {"privacy_budget_epsilon_per_day": 1e7},
        {"privacy_delta": 1.0},
        {"privacy_delta": 2e-3},
        {"privacy_delta": 0},
        {"name": "x"},
    ):
        r = client.patch("/api/organisation", json=bad)
        assert r.status_code == 422, (bad, r.text)
    for bad, field in (({"privacy_budget_epsilon_per_day": 0}, "privacy_budget_epsilon_per_day"),
                       ({"privacy_delta": 2e-3}, "privacy_delta")):
        assert client.patch("/api/organisation", json=bad).json()["field"] == field
    assert set_budget(client, 5.0, privacy_delta=1e-3)["delta"] == 1e-3  # the largest
    out = set_budget(client, 5.0, privacy_delta=1e-7)
    assert out["epsilon_per_day"] == 5.0 and out["delta"] == 1e-7
    out = client.patch("/api/organisation", json={"privacy_delta": 1e-6}).json()
    assert out["epsilon_per_day"] == 5.0  # not given: kept
    assert set_budget(client, None)["set"] is False
    db = Database.from_settings(settings)
    try:
        with db.read() as s:
            entries = [
                e
                for e in audit_repo.list_entries(session=s, organisation_id=1, limit=50, offset=0)
                if e.action == "budget_changed"
            ]
    finally:
        db.dispose()
    assert len(entries) == 4 and entries[-1].detail["epsilon_per_day"] == 5.0


def test_releases_of_another_organisation_are_not_found(client, world, settings):
    from fastapi.testclient import TestClient

    from dpflex.api.app import create_app
    from service_support import bearer, create_key

    set_budget(client, 100.0)
    made = _release(client, world["run_id"]).json()
    other = create_key(settings, email="admin@other.example", org="Other")
    with TestClient(
        create_app(settings.model_copy(update={"embedded_worker": False})), headers=bearer(other)
    ) as c:
        assert c.get(f"/api/releases/{made['id']}").status_code == 404
        assert c.delete(f"/api/releases/{made['id']}").status_code == 404
        assert c.get("/api/releases").json() == []
        assert c.post(f"/api/runs/{world['run_id']}/releases").status_code == 404
    assert (
        SECRET_BUILDINGS[0] in client.get(f"/api/runs/{world['run_id']}/buildings.csv").text
    )  # the fixture's ids are real


def test_a_gaussian_release_spends_what_its_sigma_reveals_composed_at_the_organisations_delta(
        client, world):
    from dpflex.core.accounting import StepMechanism, composed_epsilon
    from dpflex.core.privacy import PrivacySpec
    from service_support import wait_for_status

    set_budget(client, 1000.0, privacy_delta=1e-5)
    body = {"mechanism": "gaussian", "epsilon": 0.5, "sensitivity_kw": 3.0, "delta": 1e-6}
    r = client.post(
        "/api/runs",
        json={
            "fleet_id": world["fleet_id"],
            "profile_id": world["profile_id"],
            "control": {"controller": "greedy"},
            "privacy": body,
        },
    )
    assert r.status_code == 202, r.text
    assert wait_for_status(client, r.json()["id"])["status"] == "succeeded"
    made = client.post(f"/api/runs/{r.json()['id']}/releases").json()
    sigma = PrivacySpec(**body).scale_kw
    mech = StepMechanism(mechanism="gaussian", noise_scale_kw=sigma, sensitivity_kw=3.0)
    assert made["spend"]["noise_scale_kw"] == pytest.approx(sigma)
    assert made["delta_per_step"] == 1e-5
    assert made["epsilon_per_step"] == pytest.approx(composed_epsilon([(mech, 1)], 1e-5))
    assert made["epsilon_per_day_spent"] == pytest.approx(
        composed_epsilon([(mech, PROFILE_STEPS)], 1e-5))
    page = client.get(
        "/" + made["url"].split("://", 1)[1].split("/", 1)[1], headers={"Authorization": ""}
    )
    assert "Gaussian" in page.text and "(ε, δ)-differential privacy" in page.text




def test_nothing_of_a_source_without_its_sensitivity_is_released(client):
    fleet_id, profile_id = upload_inputs(client, sensitivity_kw=None)
    set_budget(client, 100.0)
    run_id = succeeded_run(client, fleet_id, profile_id)  # runs work without it
    r = _release(client, run_id)
    assert r.status_code == 409, r.text
    assert "Default" in r.json()["detail"] and "an admin sets its sensitivity" in r.json()[
        "detail"]
    preview = client.get(f"/api/runs/{run_id}/releases/preview").json()
    assert preview["releasable"] is False and "sensitivity" in preview["reason"]
    assert client.get("/api/releases").json() == []
    # once an admin sets it, the run's noise is accounted against it
    set_source_sensitivity(client, 3.0)
    made = _release(client, run_id)
    assert made.status_code == 201, made.text
    assert made.json()["epsilon_per_step"] == pytest.approx(EPSILON)
    assert DELTA == client.get("/api/organisation/privacy-budget").json()["delta"]


def test_public_steps_of_a_run_spend_nothing(client, world, settings):
    import sqlalchemy as sa

    from dpflex.storage.models import RunResultRow

    set_budget(client, 100.0)
    db = Database.from_settings(settings)
    try:  # the run's manifest records its first five steps as public (night, PV 0)
        with db.write() as s:
            row = s.get(RunResultRow, world["run_id"])
            manifest = json.loads(row.manifest_json)
            manifest["privacy"]["public_steps"] = {"count": 5, "steps": [0, 1, 2, 3, 4]}
            s.execute(sa.update(RunResultRow).where(RunResultRow.run_id == world["run_id"])
                      .values(manifest_json=json.dumps(manifest)))
    finally:
        db.dispose()
    made = _release(client, world["run_id"])
    assert made.status_code == 201, made.text
    body = made.json()
    assert body["new_instants"] == PROFILE_STEPS - 5
    assert body["spend"]["public_steps"] == 5
    assert body["budget"]["worst_window"]["spends_release"] == PROFILE_STEPS - 5
    assert body["epsilon_per_day_spent"] == pytest.approx(composed(1, steps=PROFILE_STEPS - 5))
    page = _public(client, body["url"])
    assert "5 public (released as 0 without noise)" in page.text
