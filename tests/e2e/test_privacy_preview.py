"""The new-run form's privacy preview renders what the server's accountant says (the
accounting computed in one place) and aborts the request whose settings have changed, so
its answer can never arrive after them. Real Chromium against a real ``dpflex serve``."""

from __future__ import annotations

import json
from typing import Any

from playwright.sync_api import expect

ACCOUNTING = "**/api/privacy/accounting"
SENTINEL_DAY = 777.0  # no window counting in the page could produce it


def _epsilon(route: Any) -> float:
    return float(json.loads(route.request.post_data)["privacy"]["epsilon"])


def test_the_preview_shows_the_servers_figures_and_drops_a_stale_answer(
    page: Any, long_inputs: dict[str, Any]
) -> None:
    held: list[Any] = []

    def handler(route: Any) -> None:
        eps = _epsilon(route)
        if eps == 0.5:  # held back until the settings have moved on
            held.append(route)
            return
        if eps == 0.25:  # the server's answer, with a per-day figure only it can give
            response = route.fetch()
            body = response.json()
            body["accounting"]["epsilon_per_day"] = SENTINEL_DAY
            body["accounting"]["steps_per_day"] = 5
            route.fulfill(response=response, json=body)
            return
        route.continue_()

    page.route(ACCOUNTING, handler)
    page.goto(f"/new-run?fleet={long_inputs['fleet']['id']}&profile={long_inputs['profile']['id']}")
    page.fill("#run-sensitivity", "3")
    expect(page.locator("#privacy-live")).to_have_attribute("data-accounting", "ready")
    with page.expect_request(
        lambda r: "privacy/accounting" in r.url and '"epsilon":0.5' in (r.post_data or "")
    ):
        page.fill("#run-epsilon", "0.5")
    for _ in range(400):  # hang guard: the handler runs as Playwright dispatches events
        if held:
            break
        page.wait_for_timeout(25)
    assert len(held) == 1
    expect(page.locator("#ledger-day")).to_have_text("…")  # waiting for the server
    page.fill("#run-epsilon", "0.25")
    expect(page.locator("#ledger-day")).to_have_text("777")
    expect(page.locator("#ledger-day + td")).to_have_text("5 steps × ε, basic composition")
    expect(page.locator("#scale-b")).to_have_text("12 kW")  # 3 kW / 0.25, from the server
    # the request for 0.5 was aborted when the settings moved on: its answer, let through
    # now (last), has no request left to answer
    for _ in range(400):  # hang guard: the failure is reported as Playwright dispatches events
        if held[0].request.failure:
            break
        page.wait_for_timeout(25)
    assert held[0].request.failure == "net::ERR_ABORTED", held[0].request.failure
    try:
        held[0].continue_()
    except Exception:  # noqa: BLE001  Playwright may refuse to continue an aborted request
        pass
    page.evaluate("() => new Promise((done) => requestAnimationFrame(() => done()))")
    expect(page.locator("#ledger-day")).to_have_text("777")
    expect(page.locator("#scale-b")).to_have_text("12 kW")
    expect(page.locator("#ledger-step")).to_have_text("0.25")


def test_a_refused_accounting_leaves_no_figure_standing(
    page: Any, long_inputs: dict[str, Any]
) -> None:
    page.goto(f"/new-run?fleet={long_inputs['fleet']['id']}&profile={long_inputs['profile']['id']}")
    page.fill("#run-epsilon", "1e-9")  # the page sends it; the server refuses it (422)
    expect(page.locator(".accounting-error")).to_contain_text("epsilon")
    for cell in (
        "#ledger-hour",
        "#ledger-day",
        "#ledger-run-pure",
        "#ledger-run-approx",
        "#scale-b",
    ):
        expect(page.locator(cell)).to_have_text("–")


def test_a_daily_target_shows_the_calibrated_noise_and_the_pld_guarantee(
    page: Any, long_inputs: dict[str, Any]
) -> None:
    page.goto(f"/new-run?fleet={long_inputs['fleet']['id']}&profile={long_inputs['profile']['id']}")
    page.fill("#run-sensitivity", "3")
    expect(page.locator("#privacy-live")).to_have_attribute("data-accounting", "ready")
    # the per-step preview already shows the PLD and basic figures per 24 h .. 365 days
    expect(page.locator("#guarantee-live-table-per_365d-pld")).not_to_be_empty()
    page.select_option("#run-privacy-mode", "daily")
    expect(page.locator("#run-epsilon")).to_be_disabled()
    with page.expect_response(
        lambda r: "privacy/accounting" in r.url and '"epsilon_per_day":2' in (
            r.request.post_data or "")
    ) as answer:
        page.fill("#run-epsilon-day", "2")
    out = answer.value.json()
    assert out["daily_target"]["epsilon_per_day"] == 2
    assert out["daily_target"]["achieved_epsilon_per_day"] <= 2
    expect(page.locator("#daily-target")).to_contain_text("Calibrated to ε = 2 per 24 h")
    shown_b = float(page.locator("#scale-b").inner_text().split()[0].replace(",", ""))
    assert abs(shown_b - out["noise_scale_kw"]) <= 1e-3 * out["noise_scale_kw"]
    pld_day = page.locator("#guarantee-live-table-per_24h-pld").inner_text()
    assert abs(float(pld_day) - out["accounting"]["guarantee"]["per_24h"]["epsilon_pld"]) < 1e-3
    assert float(pld_day) <= 2.0


def test_the_form_starts_from_the_profiles_pv_source_sensitivity(
        page: Any, server: Any, long_inputs: dict[str, Any]) -> None:
    from service_support import profile_csv

    c = server.client
    source = c.post("/api/pv-sources", json={"name": "Roof with a cap", "sensitivity_kw": 7.5})
    assert source.status_code == 201, source.text
    capped = c.post("/api/profiles", data={"name": "capped day",
                                           "pv_source_id": str(source.json()["id"])},
                    files={"file": ("capped.csv", profile_csv(40), "text/csv")})
    assert capped.status_code == 201, capped.text
    page.goto(f"/new-run?fleet={long_inputs['fleet']['id']}&profile={capped.json()['id']}")
    expect(page.locator("#run-sensitivity")).to_have_value("7.5")
    expect(page.locator("#run-sensitivity-hint")).to_contain_text(
        "PV source “Roof with a cap” has ΔQ 7.5 kW")
    # a profile of a source without a sensitivity keeps the form's own default and hint
    page.select_option("#run-profile", str(long_inputs["profile"]["id"]))
    expect(page.locator("#run-sensitivity-hint")).to_contain_text("The most one household")
    # a value the operator typed is theirs: choosing the capped profile again keeps it
    page.fill("#run-sensitivity", "9")
    page.select_option("#run-profile", str(capped.json()["id"]))
    expect(page.locator("#run-sensitivity")).to_have_value("9")
