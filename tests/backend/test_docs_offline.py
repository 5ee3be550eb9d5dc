"""/docs works on an offline bench PC: every asset it names is served by the backend."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.launcher import launch
from tests.backend.conftest import free_port, make_settings
from tests.ui.conftest import BASE_ARGS, CHROMIUM

pytestmark = pytest.mark.timeout(120)


def test_docs_page_needs_no_network(tmp_path: Path) -> None:
    app = create_app(make_settings(tmp_path, free_port()))
    with TestClient(app) as c:
        page = c.get("/docs")
        assert page.status_code == 200
        urls = re.findall(r"""(?:src|href|url)\s*[:=]\s*['"]([^'"]+)['"]""", page.text)
        assert urls, page.text
        for u in urls:
            assert not u.startswith(("http://", "https://", "//")), u
            assert c.get(u).status_code == 200, u


def test_docs_render_the_operations_in_chromium_offline(tmp_path: Path) -> None:
    """Swagger UI must read FastAPI's `openapi: 3.1.0` (Swagger UI 4 could not: "does not
    specify a valid version field") and list the operations, with every request that leaves
    127.0.0.1 blocked."""
    from playwright.sync_api import sync_playwright

    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} missing: run `make ui-deps` (apt-get install chromium)")
    launched = launch(make_settings(tmp_path, free_port(), port=free_port()))
    outside: list[str] = []
    errors: list[str] = []

    def only_loopback(route: Any) -> None:
        if urlsplit(route.request.url).hostname == "127.0.0.1":
            route.continue_()
        else:
            outside.append(route.request.url)
            route.abort()

    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=BASE_ARGS,
                                         headless=True)
            try:
                ctx = browser.new_context()
                ctx.route("**/*", only_loopback)
                page = ctx.new_page()
                page.on("pageerror", lambda e: errors.append(str(e)))
                page.goto(f"{launched.url}/docs")
                health = page.locator(".opblock-summary-path[data-path='/api/health']")
                health.wait_for(state="visible", timeout=30_000)
                assert page.locator(".opblock").count() > 10  # the whole API, not one route
                assert "Unable to render this definition" not in page.content()
            finally:
                browser.close()
    finally:
        launched.stop()
    assert not outside, outside
    assert not errors, errors
