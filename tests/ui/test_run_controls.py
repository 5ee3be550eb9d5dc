"""The console's run controls follow the commands the worker publishes with its status
(``allowed``, ``refused``, through /api/benches and the live WebSocket): a button the worker
does not take now is disabled with the worker's own reason as its title, and enabled once the
worker takes it (Reset: refused while idle and running, taken when the run has finished).
Real worker only (the worker double has a state table of its own)."""

from __future__ import annotations

from typing import Any

import pytest
from playwright.sync_api import expect

from tests.helpers import wait_for
from tests.ui.conftest import WORKER, Stack, login, shot
from tests.ui.test_console import start_short_run
from tests.ui.test_run_detail import _idle

pytestmark = [pytest.mark.browser,
              pytest.mark.skipif(WORKER != "real", reason="the real worker's table")]


def _status(stack: Stack, state: str) -> dict[str, Any]:
    api = stack.api("otto")
    st: dict[str, Any] = wait_for(
        lambda: (s := api.get(f"/api/benches/{stack.bench}").json()["status"])["state"] == state
        and s, 60.0, f"bench {state}")
    return st


def _shot(page: Any, name: str) -> None:
    page.evaluate("window.scrollTo(0, 0)")
    shot(page, f"controls-{name}")


def test_buttons_follow_the_workers_allowed_commands(page: Any, stack: Stack) -> None:
    _idle(stack)
    login(page, stack, "otto")
    page.goto(f"{stack.url}/#/console/{stack.bench}")
    expect(page.locator("#conn")).to_contain_text("live")
    st = _status(stack, "idle")
    assert "start" in st["allowed"] and "reset" not in st["allowed"], st
    why = st["refused"]["reset"]
    assert why.startswith("cannot reset: run is idle"), why
    expect(page.locator("#btn-reset")).to_be_disabled()
    expect(page.locator("#btn-reset")).to_have_attribute("title", why)
    expect(page.locator("#why-reset")).to_have_text(why.removeprefix("cannot reset: "))
    expect(page.locator("#btn-start")).to_be_enabled()
    expect(page.locator("#btn-start")).to_have_attribute("title", "")
    _shot(page, "console-idle")

    start_short_run(page)
    expect(page.locator("#state .badge")).to_have_text("running")
    st = _status(stack, "running")
    expect(page.locator("#btn-pause")).to_be_enabled()
    expect(page.locator("#btn-reset")).to_have_attribute("title", st["refused"]["reset"])
    expect(page.locator("#btn-start")).to_have_attribute("title", st["refused"]["start"])
    _shot(page, "console-running")

    expect(page.locator("#state .badge")).to_have_text("finished", timeout=60_000)
    st = _status(stack, "finished")
    assert {"start", "reset"} <= set(st["allowed"]), st
    expect(page.locator("#btn-reset")).to_be_enabled()
    expect(page.locator("#btn-reset")).to_have_attribute("title", "")
    expect(page.locator("#btn-pause")).to_have_attribute("title", st["refused"]["pause"])
    _shot(page, "console-finished")
    page.locator("#btn-reset").click()
    expect(page.locator("#state .badge")).to_have_text("idle")
    expect(page.locator("#btn-reset")).to_be_disabled()
