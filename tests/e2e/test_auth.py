"""Browser tests of signing in and out (Chromium): the sign-in page, sign-out, a session
ended by a password change, and a page on another origin (a second local port) whose
auto-submitted form post and ``no-cors`` fetch reach the API with the session cookie
(same site, so SameSite=Lax sends it) and are refused without changing anything."""

from __future__ import annotations

import http.server
import itertools
import threading
from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from dashboard_support import VIEWPORT, Server, screenshot
from service_support import create_key, fleet_csv, free_port, profile_csv

PASSWORD = "e2e password 12345"
_users = itertools.count()


def _new_user(server: Server, role: str = "operator") -> str:
    email = f"e2e{next(_users)}@example.org"
    create_key(server.settings, email=email, role=role, password=PASSWORD)
    return email


@pytest.fixture
def anonymous_page(browser: Any, server: Server) -> Iterator[Any]:
    context = browser.new_context(viewport=VIEWPORT, base_url=server.url)
    pg = context.new_page()
    pg.set_default_timeout(20_000)
    try:
        yield pg
    finally:
        context.close()


def _sign_in_through_the_page(page: Any, email: str, password: str = PASSWORD) -> None:
    page.fill("#signin-email", email)
    page.fill("#signin-password", password)
    page.click("#signin-form button[type=submit]")


def test_an_anonymous_visitor_signs_in_on_the_sign_in_page(anonymous_page: Any,
                                                           server: Server) -> None:
    page = anonymous_page
    email = _new_user(server)
    page.goto("/fleets")
    page.wait_for_url("**/sign-in?next=%2Ffleets")
    _sign_in_through_the_page(page, email, "not the password at all")
    page.wait_for_selector("#signin-error:has-text('wrong e-mail or password')")
    _sign_in_through_the_page(page, email)
    page.wait_for_url("**/fleets")
    page.wait_for_selector(f"#account-email:has-text('{email}')")
    cookie = next(c for c in page.context.cookies() if c["name"] == "dpflex_session")
    assert cookie["httpOnly"] and cookie["sameSite"] == "Lax"
    assert page.evaluate("document.cookie") == ""  # the page's scripts cannot read it
    screenshot(page, "signed-in-fleets")


def test_sign_out_ends_the_session_on_the_server(anonymous_page: Any, server: Server) -> None:
    page = anonymous_page
    email = _new_user(server)
    page.goto("/sign-in")
    _sign_in_through_the_page(page, email)
    page.wait_for_url("**/runs")
    token = next(c["value"] for c in page.context.cookies() if c["name"] == "dpflex_session")
    page.click("#sign-out")
    page.wait_for_url("**/sign-in?reason=signed-out")
    page.wait_for_selector("#signin-reason")
    assert httpx.get(f"{server.url}/api/session", cookies={"dpflex_session": token},
                     timeout=10).status_code == 401
    page.goto("/runs")
    page.wait_for_url("**/sign-in?next=%2Fruns")


def test_a_password_change_ends_every_session_and_key_of_the_user(browser: Any,
                                                          server: Server) -> None:
    email = _new_user(server)
    contexts = [browser.new_context(viewport=VIEWPORT, base_url=server.url) for _ in range(2)]
    try:
        first, second = (c.new_page() for c in contexts)
        for page in (first, second):
            page.set_default_timeout(20_000)
            page.goto("/sign-in")
            _sign_in_through_the_page(page, email)
            page.wait_for_url("**/runs")
        first.goto("/account")
        first.click("#key-form button[type=submit]")  # a key made in this session
        key = first.inner_text("#new-key-value")
        auth = {"authorization": f"Bearer {key}"}
        assert httpx.get(f"{server.url}/api/runs", headers=auth, timeout=10).status_code == 200
        assert not first.is_checked("#password-revoke-keys")  # keeping keys is the default
        first.check("#password-revoke-keys")
        first.fill("#password-current", PASSWORD)
        first.fill("#password-new", "a brand new password")
        first.click("#password-form button[type=submit]")
        first.wait_for_selector("#signin-reason:has-text('Your password was changed')")
        assert "reason=password-changed" in first.url
        assert httpx.get(f"{server.url}/api/runs", headers=auth, timeout=10).status_code == 401
        second.goto("/fleets")  # the other browser's session ended too
        second.wait_for_url("**/sign-in?next=%2Ffleets")
        _sign_in_through_the_page(second, email)
        second.wait_for_selector("#signin-error:has-text('wrong e-mail or password')")
        _sign_in_through_the_page(second, email, "a brand new password")
        second.wait_for_url("**/fleets")
    finally:
        for c in contexts:
            c.close()


ATTACK = """<!doctype html><html><body>
<form id="plant" method="POST" enctype="multipart/form-data" action="{target}/api/fleets">
<input name="name" value="planted by another site">
<textarea name="file">{csv}</textarea></form>
<script>
fetch("{target}/api/runs/{run_id}/cancel", {{method: "POST", mode: "no-cors",
                                             credentials: "include"}})
  .finally(() => {{ document.title = "fetched"; document.getElementById("plant").submit(); }});
</script></body></html>"""


class _AttackerSite:
    """A page on another origin (another port of 127.0.0.1: the same site)."""

    def __init__(self, html: str) -> None:
        body = html.encode()

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 - http.server's name
                self.send_response(200)
                self.send_header("content-type", "text/html; charset=utf-8")
                self.send_header("content-length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def log_message(self, *args: Any) -> None:
                pass

        self.port = free_port()
        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", self.port), Handler)
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()
        self.url = f"http://127.0.0.1:{self.port}/"

    def stop(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def test_a_cross_origin_form_post_and_no_cors_fetch_are_refused(page: Any,
                                                                 server: Server) -> None:
    """``page`` is signed in as the admin; the attacker's page, opened in the same
    browser, posts a fleet with a form and cancels a running run with a no-cors fetch."""
    c = server.client
    fleet = c.post("/api/fleets", data={"name": "victim fleet"},
                   files={"file": ("f.csv", fleet_csv(400), "text/csv")}).json()
    profile = c.post("/api/profiles", data={"name": "victim profile"},
                     files={"file": ("p.csv", profile_csv(400, 1, 5), "text/csv")}).json()
    run = c.post("/api/runs", json={
        "fleet_id": fleet["id"], "profile_id": profile["id"],
        "privacy": {"epsilon": 0.5, "sensitivity_kw": 3.0, "seed": 1},
        "control": {"controller": "greedy"}}).json()
    fleets_before = {f["id"] for f in c.get("/api/fleets", params={"limit": 1000}).json()}
    page.goto("/runs")
    page.wait_for_selector("#account-email")  # signed in: the cookie is in this browser
    sent: list[Any] = []
    page.context.on("request", sent.append)
    responses: list[tuple[str, int]] = []
    page.context.on("response", lambda r: responses.append((r.url, r.status)))
    site = _AttackerSite(ATTACK.format(target=server.url, run_id=run["id"], csv=fleet_csv(3)))
    try:
        attacker = page.context.new_page()
        attacker.goto(site.url)
        attacker.wait_for_url(f"{server.url}/api/fleets")  # the form was submitted
        attacker.wait_for_load_state()
        assert "CsrfError" in attacker.content()
        screenshot(attacker, "cross-origin-form-refused", full_page=False)
    finally:
        site.stop()
    cancel = f"{server.url}/api/runs/{run['id']}/cancel"
    requests = [(r.method, r.url, "dpflex_session" in r.all_headers().get("cookie", ""))
                for r in sent]
    # the form post went out with the session cookie (same site: SameSite=Lax sends it);
    # the fetch went out too (Chromium may leave the cookie off a no-cors fetch)
    assert ("POST", f"{server.url}/api/fleets", True) in requests, requests
    assert any(m == "POST" and u == cancel for m, u, _ in requests), requests
    assert (f"{server.url}/api/fleets", 403) in responses, responses
    assert any(u == cancel and s in (401, 403) for u, s in responses), responses
    fleets_after = {f["id"] for f in c.get("/api/fleets", params={"limit": 1000}).json()}
    assert fleets_after == fleets_before
    state = c.get(f"/api/runs/{run['id']}").json()
    # the refused cancel changed nothing (the run may have finished meanwhile on its own)
    assert state["cancel_requested"] is False and state["status"] != "cancelled"
    c.post(f"/api/runs/{run['id']}/cancel")  # the owner may still stop it (clean-up)


@pytest.mark.parametrize("next_param", ["/%5C127.0.0.2:8199/x", "/%09/127.0.0.2:8199/x",
                                        "/%0A/127.0.0.2:8199/x", "//127.0.0.2:8199/x",
                                        "https://127.0.0.2:8199/x", "/%5C%5C127.0.0.2/x"])
def test_sign_in_never_leaves_the_dashboard_whatever_next_says(anonymous_page: Any,
                                                               server: Server,
                                                               next_param: str) -> None:
    """``next`` is resolved by the URL parser and kept only on the dashboard's own origin."""
    page = anonymous_page
    email = _new_user(server)
    page.goto(f"/sign-in?next={next_param}")
    _sign_in_through_the_page(page, email)
    page.wait_for_url(f"{server.url}/runs")
    page.wait_for_selector(f"#account-email:has-text('{email}')")


def test_sign_in_keeps_a_next_page_of_the_dashboard_with_its_query(anonymous_page: Any,
                                                                    server: Server) -> None:
    page = anonymous_page
    email = _new_user(server)
    page.goto("/sign-in?next=%2Fruns%3Fstatus%3Ddone")
    _sign_in_through_the_page(page, email)
    page.wait_for_url(f"{server.url}/runs?status=done")


PHONE = {"width": 390, "height": 844}
SIZES = [pytest.param(VIEWPORT, id="1280x800"), pytest.param(PHONE, id="390x844")]


def _passwordless_link(server: Server) -> str:
    """A new admin of Local without a password and a one-time sign-in link of theirs, as
    ``dpflex serve`` prints for the first-run admin: the link's URL."""
    from datetime import timedelta

    from dpflex.services import accounts
    from dpflex.services.tokens import new_token, token_hash
    from dpflex.storage import credentials as cred_repo
    from dpflex.storage.clock import utcnow
    from dpflex.storage.database import Database

    db = Database.from_settings(server.settings)
    try:
        user, _ = accounts.create_user(db, organisation="Local", role="admin", password=None,
                                       email=f"first{next(_users)}@example.org",
                                       actor_name="tests")
        token = new_token()
        with db.write() as session:
            now = utcnow()
            cred_repo.create_link(session=session, user_id=user.id, token_hash=token_hash(token),
                                  now=now, expires_at=now + timedelta(hours=1))
    finally:
        db.dispose()
    return f"{server.url}/api/session/link/{token}"


@pytest.fixture
def anonymous_sized(request: pytest.FixtureRequest, browser: Any, server: Server) -> Iterator[Any]:
    context = browser.new_context(viewport=request.param, base_url=server.url)
    pg = context.new_page()
    pg.set_default_timeout(20_000)
    pg.viewport = request.param
    try:
        yield pg
    finally:
        context.close()


def _make_key(page: Any) -> str:
    page.click("#key-form button[type=submit]")
    key = str(page.inner_text("#new-key-value")).strip()
    assert key.startswith("dpf_")
    return key


def _works(server: Server, key: str) -> bool:
    r = httpx.get(f"{server.url}/api/runs", headers={"Authorization": f"Bearer {key}"},
                  timeout=30)
    return r.status_code == 200


@pytest.mark.parametrize("anonymous_sized", SIZES, indirect=True)
def test_the_one_time_link_lands_on_the_account_page_and_a_first_password_keeps_keys(
        anonymous_sized: Any, server: Server) -> None:
    page = anonymous_sized
    size = f"{page.viewport['width']}x{page.viewport['height']}"
    link = _passwordless_link(server)
    page.goto(link, wait_until="domcontentloaded")
    page.wait_for_selector("#set-password-prompt:has-text('Set a password first')")
    assert page.url == f"{server.url}/account?welcome=1"
    assert page.evaluate("document.activeElement.id") == "password-new"
    assert page.locator("#password-revoke-keys").count() == 0  # a first password revokes none
    key = _make_key(page)
    screenshot(page, f"first-password-{size}")
    page.fill("#password-new", "my first password 1")
    page.click("#password-form button[type=submit]")
    page.wait_for_url("**/sign-in?reason=password-set&keys_revoked=0")
    page.wait_for_selector("#signin-reason:has-text('No API key was revoked.')")
    assert _works(server, key)
    # the used link, opened again: a page that says so and leads to the sign-in page
    page.goto(link, wait_until="domcontentloaded")
    page.wait_for_selector("#link-refused:has-text('unknown, used or expired')")
    screenshot(page, f"used-link-{size}")
    page.click("#link-sign-in")
    page.wait_for_url(f"{server.url}/sign-in")


@pytest.mark.parametrize("anonymous_sized", SIZES, indirect=True)
def test_a_password_change_keeps_keys_unless_ticked_and_says_how_many_went(
        anonymous_sized: Any, server: Server) -> None:
    page = anonymous_sized
    size = f"{page.viewport['width']}x{page.viewport['height']}"
    email = _new_user(server)
    page.goto("/sign-in?next=%2Faccount", wait_until="domcontentloaded")
    _sign_in_through_the_page(page, email)
    page.wait_for_url("**/account")
    page.wait_for_selector("#password-form")
    box = page.locator("#password-revoke-keys")
    assert box.is_visible() and not box.is_checked()
    assert page.locator("#set-password-prompt").count() == 0
    kept = _make_key(page)
    page.fill("#password-current", PASSWORD)
    page.fill("#password-new", "second password 12")
    page.click("#password-form button[type=submit]")
    page.wait_for_selector("#signin-reason:has-text('No API key was revoked.')")
    assert _works(server, kept)
    _sign_in_through_the_page(page, email, "second password 12")
    page.wait_for_url("**/runs")
    page.goto("/account", wait_until="domcontentloaded")
    gone = _make_key(page)
    page.fill("#password-current", "second password 12")
    page.fill("#password-new", "third password 123")
    page.check("#password-revoke-keys")
    screenshot(page, f"password-change-{size}")
    page.click("#password-form button[type=submit]")
    # the two made here and the one _new_user made
    page.wait_for_selector("#signin-reason:has-text('3 API keys were revoked.')")
    assert not _works(server, gone) and not _works(server, kept)
