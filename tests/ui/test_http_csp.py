"""The console under its Content-Security-Policy (Chromium): its pages and the embedded Rerun
viewer work with no CSP violation but the viewer's calls off the machine, and a page of
another site cannot frame the console. The Users page's "End sessions" control logs a user
out everywhere."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from playwright.sync_api import expect

from tests.helpers import wait_for
from tests.ui.conftest import SWIFTSHADER_ARGS, Stack, _launch, login, shot

SHOTS = Path("/work/notes/shots")


def _copy(path: Path, name: str) -> None:
    if SHOTS.is_dir():
        shutil.copy(path, SHOTS / f"i14-http-{name}.png")


def test_console_and_viewer_run_under_the_csp(playwright_instance: Any, stack: Stack) -> None:
    browser = _launch(playwright_instance, SWIFTSHADER_ARGS)
    try:
        ctx = browser.new_context(viewport={"width": 1280, "height": 720})
        page = ctx.new_page()
        page.set_default_timeout(30_000)
        violations: list[str] = []
        page.on("console", lambda m: violations.append(f"{m.text} @ {m.location}")
                if "Content Security Policy" in m.text else None)
        login(page, stack, "otto")
        for view in ("benches", "params", "cycles", "history", "studies"):
            page.goto(f"{stack.url}/#/{view}")
            page.wait_for_load_state("networkidle")
        # the console shows the viewer once a run sends data ("Waiting for a run" before)
        api = stack.api("otto")
        stack.make_idle()
        r = api.post(f"/api/benches/{stack.bench}/runs", json={"cycle": "nedc"})
        assert r.status_code == 201, r.text
        page.goto(f"{stack.url}/#/console/{stack.bench}")
        expect(page.frame_locator("#rerun").locator("canvas")).to_be_visible(timeout=90_000)
        page.wait_for_timeout(3000)
        # the progress bar's width is set through the CSSOM (a style attribute is blocked)
        wait_for(lambda: page.locator(".progress-fill").first.evaluate("e => e.style.width")
                 not in ("", "0%", "0.0%"), 30.0, "the cycle progress bar filled", poll_s=0.5)
        _copy(shot(page, "http-csp-console-viewer"), "console-viewer")
        # The only requests any policy blocks are the viewer's own calls off the machine
        # (its release check and analytics, blocked by the viewer relay's policy).
        inside = [v for v in violations
                  if not any(host in v for host in ("api.github.com", "rerun.io"))]
        assert inside == [], inside
        # another site's page framing the console gets an empty frame
        evil = ctx.new_page()
        evil.set_content(f'<iframe id="f" src="{stack.url}/" width="600" height="300"></iframe>')
        evil.wait_for_timeout(2000)
        frame = evil.frame_locator("#f")
        expect(frame.locator("header.topbar")).to_have_count(0)
        ctx.close()
    finally:
        browser.close()
        api = stack.api("otto")
        if stack.bench_state() in ("running", "paused", "starting"):
            api.post(f"/api/benches/{stack.bench}/abort")
        if stack.bench_state() not in ("idle", "offline"):
            wait_for(lambda: stack.bench_state() in ("aborted", "finished", "failed", "fault",
                                                     "idle"), 30.0, "run ended")
            api.post(f"/api/benches/{stack.bench}/reset")


def test_admin_ends_a_users_sessions_from_the_users_page(page: Any, stack: Stack) -> None:
    svc = stack.app.state.services
    from backend.repos import Role
    from backend.security import hash_password
    from tests.ui.conftest import PASSWORD

    if svc.repo.user_by_name("ada") is None:
        svc.repo.add_user("ada", Role.admin, hash_password(PASSWORD))
    vera = stack.api("vera")
    vera.headers.pop("Authorization", None)
    r = vera.post("/api/auth/login", json={"username": "vera", "password": PASSWORD})
    token = r.json()["token"]
    vera.cookies.clear()
    assert vera.get("/api/auth/me", headers={"Authorization": f"Bearer {token}"}).is_success
    login(page, stack, "ada")
    page.goto(f"{stack.url}/#/users")
    page.get_by_role("button", name="End the sessions of vera").click()
    expect(page.locator("#users-msg")).to_contain_text("session(s) of 'vera' ended")
    _copy(shot(page, "http-users-end-sessions"), "users-end-sessions")
    assert vera.get("/api/auth/me",
                    headers={"Authorization": f"Bearer {token}"}).status_code == 401
    stack._clients.pop("vera", None)  # its session ended: log in afresh when next needed
