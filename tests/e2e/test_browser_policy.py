"""What the browser enforces, in real Chromium: the Content-Security-Policy blocks inline
scripts and framing, the API docs page works from our origin alone, and Plotly's mode bar
has no button that sends a chart away."""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any

import pytest
from playwright.sync_api import expect

from dashboard_support import CSP_LISTENER, VIEWPORT, Server, csp_violations, screenshot
from service_support import profile_csv

INLINE = """() => {
  const s = document.createElement("script");
  s.textContent = "window.__inline = 1";
  document.head.append(s);
  const d = document.createElement("div");
  d.innerHTML = '<img src="/css/app.css" onerror="window.__handler = 1">';
  document.body.append(d);
}"""


@pytest.fixture
def bare_page(browser: Any, server: Server) -> Iterator[Any]:
    """A page without the fixture's violation check (these tests cause violations)."""
    context = browser.new_context(viewport=VIEWPORT, base_url=server.url)
    context.add_init_script(CSP_LISTENER)
    try:
        yield context.new_page()
    finally:
        context.close()


def test_the_csp_blocks_inline_scripts_and_inline_handlers(bare_page: Any) -> None:
    bare_page.goto("/runs")
    expect(bare_page.locator("main")).to_have_attribute("data-state", "ready")
    bare_page.evaluate(INLINE)
    bare_page.wait_for_function("() => (window.__cspViolations || []).length >= 2")
    assert bare_page.evaluate("() => [window.__inline, window.__handler]") == [None, None]
    blocked = " ".join(csp_violations(bare_page))
    assert "script-src-elem blocked inline" in blocked
    assert "script-src-attr blocked inline" in blocked


def test_the_dashboard_cannot_be_framed_by_another_page(bare_page: Any, server: Server
                                                        ) -> None:
    with bare_page.expect_console_message(lambda m: "frame-ancestors 'none'" in m.text), \
            bare_page.expect_event("requestfailed",
                                   lambda r: r.url == f"{server.url}/runs") as failed:
        bare_page.set_content(f'<iframe id="f" src="{server.url}/runs"></iframe>',
                              wait_until="commit")  # the page is about:blank: another origin
    assert "BLOCKED_BY_RESPONSE" in (failed.value.failure or "")
    assert bare_page.frame_locator("#f").locator("main").count() == 0


def test_the_api_docs_work_from_our_origin_alone(page: Any, server: Server) -> None:
    foreign: list[str] = []

    def only_ours(route: Any) -> None:
        if route.request.url.startswith(server.url):
            route.continue_()
        else:
            foreign.append(route.request.url)
            route.abort()

    page.route("**/*", only_ours)
    page.goto("/docs")
    operations = sum(len(v) for v in server.client.get("/openapi.json").json()["paths"].values())
    expect(page.locator(".opblock")).to_have_count(operations)
    expect(page.locator(".information-container .title")).to_contain_text("dpflex")
    page.locator(".opblock-summary", has_text="/api/health").first.click()
    page.get_by_role("button", name="Try it out").click()
    page.get_by_role("button", name="Execute").click()
    expect(page.locator(".live-responses-table tbody .response-col_status").first
           ).to_have_text("200")
    screenshot(page, "api-docs")
    assert foreign == []
    assert csp_violations(page) == []


def test_the_plotly_mode_bar_has_no_share_or_cloud_button(page: Any, server: Server) -> None:
    profile = server.client.post("/api/profiles", data={"name": "mode bar day"},
                                 files={"file": ("d.csv", profile_csv(6), "text/csv")}).json()
    page.goto("/profiles")
    page.get_by_role("button", name="Chart of profile mode bar day").click()
    chart = page.locator("#profile-chart")
    expect(chart).to_have_attribute("data-traces", "3")
    chart.hover()
    buttons = chart.locator(".modebar-btn")
    expect(buttons.first).to_be_attached()
    titles = [b.get_attribute("data-title") or "" for b in buttons.all()]
    assert "Download plot as a PNG" in " ".join(titles) or any(
        re.search("png", t, re.I) for t in titles), titles
    for title in titles:
        assert not re.search(r"share|cloud|studio|plotly|edit", title, re.I), titles
    expect(chart.locator(".modebar a[href]")).to_have_count(0)  # no logo link
    context = page.evaluate("""() => { const c = document.getElementById('profile-chart')._context;
        return {cloud: c.showSendToCloud, logo: c.displaylogo, url: c.plotlyServerURL}; }""")
    assert context == {"cloud": False, "logo": False, "url": ""}, context
    assert profile["id"] > 0
