"""A remote viewer's browser: every request that is not to the backend's origin is blocked, and
the console's Rerun viewer still shows the live run (its stream relayed by the backend, with
the session); before any run there is a plain "waiting for a run" box, not Rerun's welcome
page; a new run reloads the viewer without ever showing Chromium's error page.

The real backend, Rerun process and worker of tests/ui (its `Stack`), Debian's chromium with a
software renderer. The viewer draws on a canvas, so "shows live data" is checked on the
network (the relayed ReadMessages stream answers 200 and its bytes keep flowing while the run
goes) and by the screenshots (test-artifacts/ui/viewer-*.png)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import pytest
from playwright.sync_api import expect

from backend.routers.rerun_proxy import SERVICE
from tests.helpers import wait_for
from tests.ui.conftest import SHORT_CYCLE, SWIFTSHADER_ARGS, Stack, _launch, login, shot

pytestmark = [pytest.mark.browser, pytest.mark.timeout(600)]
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
        page.context.route("**/*", self._route(origin))
        page.on("console", lambda m: self.console.append(m.text[:300]))
        page.on("request", lambda r: self.urls.append(f"{r.method} {r.url[:120]}"))
        page.on("framenavigated", lambda f: self.error_pages.append(f.url)
                if f.url.startswith("chrome-error:") else None)
        cdp = page.context.new_cdp_session(page)
        cdp.on("Network.requestWillBeSent", self._sent)
        cdp.on("Network.responseReceived", self._response)
        cdp.on("Network.dataReceived", self._data)
        cdp.send("Network.enable")

    def _route(self, origin: str) -> Any:
        def handle(route: Any) -> None:
            url = route.request.url
            if url.startswith((origin + "/", "data:", "blob:")):
                route.continue_()
            else:
                self.blocked.append(url)
                route.abort()
        return handle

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
    ctx = browser.new_context(viewport={"width": 1280, "height": 720})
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


def remote_viewer(page: Any, stack: Stack) -> None:
    watch = Watch(page, stack.url)
    login(page, stack, "vera")  # role viewer: may watch, not control
    page.goto(f"{stack.url}/#/console/{stack.bench}")
    expect(page.locator("#conn")).to_contain_text("live")

    # no run yet: the plain waiting box, no Rerun page (nor its welcome screen)
    expect(page.locator("#viewer-waiting")).to_contain_text("Waiting for a run")
    expect(page.locator("iframe#rerun")).to_have_count(0)
    shot(page, "viewer-01-waiting-for-a-run")

    # a long cycle in real time, stopped once seen (the viewer takes a while to load here)
    r = stack.api("otto").post(f"/api/benches/{stack.bench}/runs",
                               json={"cycle": "nedc", "pace": "realtime"})
    assert r.status_code == 201, r.text
    run_id = r.json()["id"]
    expect(page.locator("#viewer-waiting")).to_have_count(0, timeout=30_000)
    # the viewer's 43 MB of wasm compile slowly on a loaded 2-core machine
    expect(page.frame_locator("#rerun").locator("canvas")).to_be_visible(timeout=150_000)
    try:
        wait_for(lambda: 200 in watch.relay_status, 120.0, "the relayed stream", poll_s=0.5)
    except AssertionError:
        raise AssertionError(f"no relayed stream; viewer log: {watch.console[-30:]}; "
                             f"requests: {watch.urls[-30:]}") from None
    wait_for(lambda: watch.relay_bytes > 0, 60.0, "stream bytes", poll_s=0.5)
    # Chromium hands a busy renderer the stream in bursts: wait for the next ones
    first = watch.relay_bytes
    wait_for(lambda: watch.relay_bytes > first + 20_000, 60.0, "more stream bytes while the "
             "run goes", poll_s=0.5)
    expect(page.locator("#viewer-lag")).to_contain_text("Plots are", timeout=15_000)
    page.wait_for_timeout(3000)
    shot(page, "viewer-02-live-run", timeout=90_000)

    # the run ends; the next run restarts Rerun and the viewer reconnects to it
    assert stack.api("otto").post(f"/api/benches/{stack.bench}/stop").status_code == 200
    wait_for(lambda: stack.api("otto").get(f"/api/runs/{run_id}").json()["status"]
             in ("finished", "aborted", "failed"), 60.0, "run ended", poll_s=0.5)
    loads = len(watch.relay_status)
    r = stack.api("otto").post(f"/api/benches/{stack.bench}/runs",
                               json={"cycle": SHORT_CYCLE, "pace": "accelerated",
                                     "speed_factor": 4})
    assert r.status_code == 201, r.text
    second = r.json()["id"]
    expect(page.locator("#viewer-lag")).to_contain_text(second, timeout=60_000)
    wait_for(lambda: 200 in watch.relay_status[loads:], 120.0, "reconnected", poll_s=0.5)
    expect(page.frame_locator("#rerun").locator("canvas")).to_be_visible(timeout=150_000)
    page.wait_for_timeout(5000)  # the reloaded viewer draws the run
    shot(page, "viewer-03-next-run", timeout=90_000)

    assert watch.error_pages == [], f"the viewer showed Chromium's error page: " \
        f"{watch.error_pages}"
    assert watch.blocked == [], f"requests to other origins: {watch.blocked}"
    assert all(s == 200 for s in watch.relay_status), watch.relay_status
