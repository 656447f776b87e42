"""The API docs page is served from our own origin: /docs names no other host, has no
inline script, and every file it loads answers 200 from /docs-static; ReDoc is off."""

from __future__ import annotations

from collections.abc import Iterator
from html.parser import HTMLParser
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from dpflex.api.app import create_app
from service_support import migrated_settings


class _Assets(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.urls: list[str] = []
        self.inline_scripts: list[str] = []
        self.handlers: list[str] = []
        self._in_script = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        values = dict(attrs)
        self.urls += [v for k, v in attrs if k in ("src", "href") and v]
        self.handlers += [k for k, _ in attrs if k.startswith("on")]
        self._in_script = tag == "script" and not values.get("src")

    def handle_endtag(self, tag: str) -> None:
        self._in_script = False

    def handle_data(self, data: str) -> None:
        if self._in_script and data.strip():
            self.inline_scripts.append(data)


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    with migrated_settings("sqlite", tmp_path) as settings, \
            TestClient(create_app(settings)) as c:
        yield c


def test_the_docs_page_loads_everything_from_our_origin(client):
    r = client.get("/docs")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    page = _Assets()
    page.feed(r.text)
    assert page.inline_scripts == [] and page.handlers == []
    assert "http:" not in r.text and "https:" not in r.text and "//" not in r.text
    assert len(page.urls) >= 3
    for url in page.urls:
        assert url.startswith("/docs-static/"), url
        asset = client.get(url)
        assert asset.status_code == 200, url
        assert asset.content, url
    kinds = {client.get(u).headers["content-type"].split(";")[0] for u in page.urls}
    assert {"text/css", "text/javascript", "image/png"} <= kinds


def test_the_page_starts_swagger_ui_on_our_schema(client):
    page = client.get("/docs").text
    assert 'data-openapi-url="/openapi.json"' in page
    init = client.get("/docs-static/dpflex-init.js").text
    assert "SwaggerUIBundle(" in init and "root.dataset.openapiUrl" in init
    assert "validatorUrl: null" in init  # no badge fetched from swagger.io
    bundle = client.get("/docs-static/swagger-ui-bundle.js").text
    assert "SwaggerUIBundle" in bundle
    assert client.get("/openapi.json").json()["openapi"].startswith("3.1")


def test_redoc_is_not_served(client):
    assert client.get("/redoc").status_code == 404
