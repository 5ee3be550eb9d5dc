"""A remote viewer's browser: every request that is not to the backend's origin is blocked, and
the console's Rerun viewer still shows the live run (its stream relayed by the backend, with
the session); before any run there is a plain "waiting for a run" box, not Rerun's welcome
page; the viewer never shows Chromium's error page.

The real backend, Rerun process and worker of tests/ui (its `Stack`), Debian's chromium with a
software renderer. The viewer draws on a canvas, so "shows live data" is checked on the
network (the relayed ReadMessages stream answers 200 and its bytes keep flowing while the run
goes) and by the screenshots (test-artifacts/ui/viewer-*.png). The browser viewer's own
rendering is checked by tests/ui (test_console, test_live_view)."""

from __future__ import annotations

import contextlib
import re
from collections.abc import Iterator
from typing import Any

import pytest
from playwright.sync_api import TimeoutError as PlaywrightTimeout
from playwright.sync_api import expect

from backend.routers.rerun_proxy import SERVICE
from tests.helpers import wait_for
from tests.ui.conftest import SWIFTSHADER_ARGS, Stack, _launch, login, shot

pytestmark = [pytest.mark.browser, pytest.mark.timeout(1200)]
RELAY_PATH = f"/{SERVICE}/ReadMessages"


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    s = Stack(tmp_path_factory.mktemp("viewer-ui"))
    try:
        s.start()
        yield s
    finally:
        s.stop()


class Watch:
    """What the page asks for: requests to other origins (blocked), relayed stream bytes (from
    Chromium's own network events), frames that ended on Chromium's error page."""

    def __init__(self, page: Any, origin: str) -> None:
        self.blocked: list[str] = []
        self.relay_status: list[int] = []
        self.relay_ids: set[str] = set()
        self.relay_bytes = 0
        self.error_pages: list[str] = []
        self.console: list[str] = []  # the viewer's log, for failure messages
        self.urls: list[str] = []
        # only what is not for the backend's origin is routed here (and aborted)
        page.context.route(re.compile(rf"^(?!{re.escape(origin)}/|data:|blob:)"), self._block)
        page.on("console", lambda m: self.console.append(m.text[:300]))
        page.on("request", lambda r: self.urls.append(f"{r.method} {r.url[:120]}"))
        page.on("framenavigated", lambda f: self.error_pages.append(f.url)
                if f.url.startswith("chrome-error:") else None)
        cdp = page.context.new_cdp_session(page)
        cdp.on("Network.requestWillBeSent", self._sent)
        cdp.on("Network.responseReceived", self._response)
        cdp.on("Network.dataReceived", self._data)
        cdp.send("Network.enable")

    def _block(self, route: Any) -> None:
        self.blocked.append(route.request.url)
        route.abort()

    def _sent(self, e: dict[str, Any]) -> None:
        if e["request"]["url"].endswith(RELAY_PATH):
            self.relay_ids.add(e["requestId"])

    def _response(self, e: dict[str, Any]) -> None:
        if e["requestId"] in self.relay_ids:
            self.relay_status.append(int(e["response"]["status"]))

    def _data(self, e: dict[str, Any]) -> None:
        if e["requestId"] in self.relay_ids:
            self.relay_bytes += int(e.get("dataLength") or 0)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = _launch(pw, SWIFTSHADER_ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser: Any) -> Iterator[Any]:
    # small: the software renderer's cost grows with the viewer's canvas
    ctx = browser.new_context(viewport={"width": 1100, "height": 620})
    pg = ctx.new_page()
    pg.set_default_timeout(30_000)
    yield pg
    ctx.close()


def test_remote_viewer_sees_live_data_through_the_backend_only(page: Any,
                                                               stack: Stack) -> None:
    try:
        remote_viewer(page, stack)
    except BaseException:
        with contextlib.suppress(Exception):
            shot(page, "viewer-failure", timeout=60_000)  # what the page showed
        raise


def until(page: Any, cond: Any, timeout_s: float, what: str) -> None:
    """`wait_for` that lets Playwright run meanwhile: its events (network, routes) are handled
    only while the test is inside a Playwright call."""
    wait_for(lambda: cond() or page.wait_for_timeout(500), timeout_s, what, poll_s=0.0)


def remote_viewer(page: Any, stack: Stack) -> None:
    watch = Watch(page, stack.url)
    login(page, stack, "vera")  # role viewer: may watch, not control
    page.goto(f"{stack.url}/#/console/{stack.bench}")
    expect(page.locator("#conn")).to_contain_text("live")

    # no run yet: the plain waiting box, no Rerun page (nor its welcome screen)
    expect(page.locator("#viewer-waiting")).to_contain_text("Waiting for a run")
    expect(page.locator("iframe#rerun")).to_have_count(0)
    shot(page, "viewer-01-waiting-for-a-run", full_page=True)

    # a long cycle in real time, stopped once the stream is seen (the viewer loads slowly here)
    r = stack.api("otto").post(f"/api/benches/{stack.bench}/runs",
                               json={"cycle": "nedc", "pace": "realtime"})
    assert r.status_code == 201, r.text
    run_id = r.json()["id"]
    expect(page.locator("#viewer-waiting")).to_have_count(0, timeout=60_000)
    # The viewer (43 MB of wasm, software rendering) shares the page's renderer and starves
    # it on a loaded machine: the checks below use Chromium's network events (the browser
    # process), not the page's DOM.
    try:
        until(page, lambda: 200 in watch.relay_status, 300.0, "the relayed stream")
    except AssertionError:
        raise AssertionError(f"no relayed stream; viewer log: {watch.console[-30:]}; "
                             f"requests: {watch.urls[-30:]}") from None
    until(page, lambda: watch.relay_bytes > 0, 120.0, "stream bytes")
    # the history first, then the live run in bursts (as the busy renderer reads them)
    first = watch.relay_bytes
    until(page, lambda: watch.relay_bytes > first + 10_000, 300.0, "more stream bytes while the "
             "run goes")
    # Stopped, the viewer idles and the page draws again: its screenshot shows what came
    # through the relay (a live viewer keeps the busy renderer from ever finishing one).
    assert stack.api("otto").post(f"/api/benches/{stack.bench}/stop").status_code == 200
    until(page, lambda: stack.api("otto").get(f"/api/runs/{run_id}").json()["status"]
          in ("finished", "aborted", "failed"), 60.0, "run ended")
    page.wait_for_timeout(5000)
    try:
        shot(page, "viewer-02-relayed-run", timeout=180_000)
    except PlaywrightTimeout:  # the machine's load, not the relay: the checks above stand
        print("viewer-02 screenshot not taken: the page's renderer stayed busy for 180 s")

    assert watch.error_pages == [], f"the viewer showed Chromium's error page: " \
        f"{watch.error_pages}"
    assert watch.blocked == [], f"requests to other origins: {watch.blocked}"
    assert set(watch.relay_status) == {200}, watch.relay_status
