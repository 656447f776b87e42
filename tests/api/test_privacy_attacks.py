"""Attacks on the privacy budget, tried as an operator would with the product's own API:
each must be refused (or spend what it reveals, so that the budget refuses it).

- A run may not claim a smaller sensitivity than its PV source's; one made before the
  source had one spends what its noise reveals against it (epsilon = Delta Q / b).
- The ledger is per source and per instant: a profile with one value changed, with a
  step appended (and the run cut to the original steps), written in another UTC offset,
  or another file of the same instants, spends on the same instants of the same source
  and is refused once the budget is spent.
- A second release of the same run (the same draw of noise) spends nothing.
"""

from __future__ import annotations

import csv
import io
from datetime import UTC, datetime, timedelta, timezone

import pytest

from release_support import (
    EPSILON_PER_DAY,
    PROFILE_STEPS,
    composed,
    set_budget,
    set_source_sensitivity,
    succeeded_run,
    upload_inputs,
)
from service_support import profile_csv, upload_profile

BASE_PROFILE = profile_csv(4)


def _rows(text: str) -> tuple[list[str], list[list[str]]]:
    table = list(csv.reader(io.StringIO(text)))
    return table[0], table[1:]


def _text(header: list[str], rows: list[list[str]]) -> str:
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerows([header, *rows])
    return out.getvalue()


def one_value_changed(text: str) -> str:
    """One night PV value 0.0 -> 0.000001 kW."""
    header, rows = _rows(text)
    pv = header.index("pv_kw")
    night = next(k for k, r in enumerate(rows) if float(r[pv]) == 0.0)
    rows[night][pv] = "0.000001"
    return _text(header, rows)


def step_appended(text: str) -> str:
    """One more step after the last (the run is then cut to the original steps)."""
    header, rows = _rows(text)
    ts = header.index("timestamp")
    last = datetime.fromisoformat(rows[-1][ts])
    step = last - datetime.fromisoformat(rows[-2][ts])
    rows.append([*rows[-1]])
    rows[-1][ts] = (last + step).isoformat()
    return _text(header, rows)


def other_utc_offset(text: str) -> str:
    """The same instants written with the offset +03:00."""
    header, rows = _rows(text)
    ts = header.index("timestamp")
    east = timezone(timedelta(hours=3))
    for r in rows:
        r[ts] = datetime.fromisoformat(r[ts]).astimezone(east).isoformat()
    return _text(header, rows)


def other_file_of_the_same_instants(text: str) -> str:
    """Another profile (another fleet size's PV) over the same instants."""
    header, rows = _rows(text)
    other_header, other_rows = _rows(profile_csv(6))
    assert [r[0] for r in other_rows] == [r[0] for r in rows]
    assert other_rows != rows
    return _text(other_header, other_rows)


VARIANTS = {
    "one value changed": one_value_changed,
    "a step appended, steps cut": step_appended,
    "another UTC offset": other_utc_offset,
    "another file of the same instants": other_file_of_the_same_instants,
}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_a_variant_of_the_released_profile_spends_on_the_same_ledger(client, variant):
    fleet_id, profile_id = upload_inputs(client, BASE_PROFILE)
    set_budget(client, EPSILON_PER_DAY)  # one release of the day
    made = client.post(f"/api/runs/{succeeded_run(client, fleet_id, profile_id)}/releases")
    assert made.status_code == 201, made.text
    text = VARIANTS[variant](BASE_PROFILE)
    assert text != BASE_PROFILE
    copy = upload_profile(client, text, name=variant)
    assert copy.status_code == 201, copy.text
    run = succeeded_run(client, fleet_id, copy.json()["id"], steps=PROFILE_STEPS)
    refused = client.post(f"/api/runs/{run}/releases")
    assert refused.status_code == 409, (variant, refused.text)
    body = refused.json()
    assert body["error"] == "PrivacyBudgetExceededError"
    assert body["budget"]["epsilon_spent"] == pytest.approx(EPSILON_PER_DAY)
    assert "none remains" in body["detail"]
    assert len(client.get("/api/releases").json()) == 1


def test_a_run_cannot_claim_less_sensitivity_than_its_source(client):
    fleet_id, profile_id = upload_inputs(client, BASE_PROFILE)  # the source: 3 kW
    body = {"fleet_id": fleet_id, "profile_id": profile_id,
            "control": {"controller": "greedy"},
            "privacy": {"mechanism": "laplace", "epsilon": 0.001, "sensitivity_kw": 1e-6}}
    r = client.post("/api/runs", json=body)
    assert r.status_code == 422, r.text
    assert r.json()["field"] == "privacy.sensitivity_kw"
    assert "3 kW" in r.json()["detail"]
    assert client.get("/api/runs").json() == []
    # more noise than the source calls for is allowed; none given: the source's
    assert client.post("/api/runs", json={**body, "privacy": {
        **body["privacy"], "sensitivity_kw": 30.0}}).status_code == 202
    run = client.post("/api/runs", json={**body, "privacy": {"epsilon": 0.5}}).json()
    assert run["privacy"]["sensitivity_kw"] == 3.0


def test_a_tiny_sensitivity_claimed_before_the_source_had_one_spends_what_its_noise_reveals(
        client):
    fleet_id, profile_id = upload_inputs(client, BASE_PROFILE, sensitivity_kw=None)
    # b = 1e-6 / 0.001 = 1e-3 kW: the reference is the private PV to a few watts
    run = succeeded_run(client, fleet_id, profile_id, epsilon=0.001, sensitivity_kw=1e-6)
    set_source_sensitivity(client, 3.0)
    set_budget(client, 48.0)
    refused = client.post(f"/api/runs/{run}/releases")
    assert refused.status_code == 409, refused.text
    assert refused.json()["error"] == "PrivacyBudgetExceededError"
    preview = client.get(f"/api/runs/{run}/releases/preview").json()
    assert preview["spend"]["epsilon_per_step"] == pytest.approx(3.0 / 1e-3)
    assert preview["releasable"] is False
    assert client.get("/api/releases").json() == []


def test_a_second_release_of_the_same_run_spends_nothing(client):
    fleet_id, profile_id = upload_inputs(client, BASE_PROFILE)
    set_budget(client, EPSILON_PER_DAY)
    run = succeeded_run(client, fleet_id, profile_id)
    first = client.post(f"/api/runs/{run}/releases")
    assert first.status_code == 201, first.text
    assert first.json()["new_instants"] == PROFILE_STEPS
    second = client.post(f"/api/runs/{run}/releases")
    assert second.status_code == 201, second.text
    spend = second.json()["spend"]
    assert spend["new_instants"] == 0 and "spends nothing" in spend["message"]
    assert second.json()["budget"]["worst_window"] is None
    ledger = client.get(f"/api/profiles/{profile_id}/ledger").json()
    assert ledger["epsilon_max_window"] == pytest.approx(EPSILON_PER_DAY)
    assert len(ledger["releases"]) == 2
    # a different draw of the same instants is another spend, which the budget refuses
    other = succeeded_run(client, fleet_id, profile_id)
    assert client.post(f"/api/runs/{other}/releases").status_code == 409


def test_the_budget_composes_the_draws_of_a_window_with_pld(client):
    fleet_id, profile_id = upload_inputs(client, BASE_PROFILE)
    set_budget(client, composed(2))
    runs = [succeeded_run(client, fleet_id, profile_id) for _ in range(3)]
    answers = [client.post(f"/api/runs/{r}/releases") for r in runs]
    assert [a.status_code for a in answers] == [201, 201, 409]
    window = answers[1].json()["budget"]["worst_window"]
    assert window["epsilon_after"] == pytest.approx(composed(2))
    assert window["epsilon_basic_after"] == pytest.approx(2 * PROFILE_STEPS * 0.5)
    assert window["spends_before"] == window["spends_release"] == PROFILE_STEPS
    start = datetime.fromisoformat(window["window_start"])
    assert start == datetime(2016, 7, 11, 5, tzinfo=UTC)  # 00:00 at -05:00
