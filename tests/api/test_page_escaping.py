"""The pages the API writes from values escape them (Jinja2 templates with autoescape,
dpflex.api.pages): a value holding ``<script>`` shows as text on the API docs page and on
the sign-in link refusal page."""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.testclient import TestClient

from dpflex.api.docs import install_docs
from dpflex.api.routers.session import _link_refused_page

HOSTILE = "<script>alert('x')</script>"


def test_the_docs_page_escapes_its_title_and_schema_address():
    app = FastAPI(title=HOSTILE, openapi_url="/openapi.json", docs_url=None, redoc_url=None)
    install_docs(app)
    page = TestClient(app).get("/docs").text
    assert "<script>alert" not in page
    assert "<title>&lt;script&gt;alert(&#39;x&#39;)&lt;/script&gt; - API docs</title>" in page
    assert 'data-openapi-url="/openapi.json"' in page


def test_the_docs_page_escapes_its_schema_address_in_the_attribute():
    app = FastAPI(title="dpflex", openapi_url='/openapi.json"><script>x</script>',
                  docs_url=None, redoc_url=None)
    install_docs(app)
    page = TestClient(app).get("/docs").text
    assert "<script>x" not in page
    assert 'data-openapi-url="/openapi.json&#34;&gt;&lt;script&gt;x&lt;/script&gt;"' in page


def test_the_sign_in_link_refusal_page_escapes_its_reason():
    page = _link_refused_page(HOSTILE)
    assert "<script>alert" not in page
    assert ('<p id="link-refused">&lt;script&gt;alert(&#39;x&#39;)&lt;/script&gt;.</p>'
            in page)
