"""The remote viewer host's browser in the deployment test (tests/security/test_deploy_site.py),
run inside that host's network namespace: ``python -m tests.security.deploy_browser ARGS``.

Debian's Chromium (Playwright) opens the backend's first-login link over HTTPS, sets the
admin's password, starts a run from the console and waits for live SOC and torque (EM or
ICE) tiles to move and for the Rerun viewer's stream, relayed by the backend, to deliver bytes.
Every request to another origin is blocked (and listed). Chromium trusts the backend's
certificate by its public key only (``--ignore-certificate-errors-spki-list``: no CA store to
load into Chromium here); the test checks the chain against the CA separately. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from playwright.sync_api import Error as PlaywrightError
from playwright.sync_api import expect, sync_playwright

from tests.helpers import wait_for
from tests.security.test_viewer_browser import Watch
from tests.ui.conftest import BASE_ARGS, CHROMIUM, SWIFTSHADER_ARGS

PASSWORD = "deploy-pass-1"


def tile(page: Any, channel: str) -> str:
    """A live tile's text, read in the page (tiles are redrawn with every frame)."""
    return str(page.evaluate("c => document.querySelector(`[data-channel=\"${c}\"] "
                             ".tile-value`)?.textContent ?? '—'", channel))


def _moved(page: Any, channels: tuple[str, ...], timeout_s: float) -> dict[str, list[str]]:
    """Wait until one of the tiles ``channels`` shows a new number: {channel: [first, now]}."""
    wait_for(lambda: all(tile(page, c) != "—" for c in channels), timeout_s,
             f"numbers in the {channels} tiles", poll_s=0.3)
    first = {c: tile(page, c) for c in channels}

    def moved() -> dict[str, list[str]]:
        now = {c: tile(page, c) for c in channels}
        return {c: [first[c], v] for c, v in now.items() if v not in ("—", first[c])}

    return dict(wait_for(moved, timeout_s, f"a {' or '.join(channels)} tile to move",
                         poll_s=0.3))


def _say(what: str) -> None:
    print(f"browser: {what}", file=sys.stderr, flush=True)


def _shot(page: Any, path: str, timeout_ms: float) -> str:
    """A screenshot, or why there is none: the Rerun viewer drawing under SwiftShader on a
    loaded machine may keep Chromium from giving one in time (not what this test checks)."""
    try:
        page.screenshot(path=path, timeout=timeout_ms, animations="disabled")
        return path
    except PlaywrightError as exc:
        return f"no screenshot: {exc.message.splitlines()[0]}"


def drive(page: Any, origin: str, login_url: str, bench: str, shot: str) -> dict[str, Any]:
    watch = Watch(page, origin)
    page.goto(login_url)
    expect(page.get_by_role("heading", name="Welcome, admin")).to_be_visible()
    page.get_by_label("New password (at least 8 characters)").fill(PASSWORD)
    page.get_by_label("Repeat the password").fill(PASSWORD)
    page.get_by_role("button", name="Set password").click()
    page.wait_for_url("**/#/benches")
    _say("logged in")
    page.goto(f"{origin}/#/console/{bench}")
    expect(page.locator("#conn")).to_contain_text("live")
    page.get_by_label("Cycle", exact=True).select_option("nedc")
    page.get_by_label("Pace", exact=True).select_option("realtime")
    page.get_by_role("button", name="Start run").click()
    expect(page.locator("#state .badge")).to_have_text("running", timeout=30_000)
    soc = _moved(page, ("soc",), 90.0)
    # the cycle starts at a standstill: whichever machine pulls away first
    torque = _moved(page, ("em_torque_nm", "ice_torque_nm"), 120.0)
    _say(f"live: {soc}, {torque}")
    # the viewer's wasm compiles slowly on a loaded 2-core machine
    expect(page.frame_locator("#rerun").locator("canvas")).to_be_visible(timeout=150_000)
    _say("viewer canvas")
    wait_for(lambda: watch.relay_bytes > 0, 90.0, "relayed stream bytes", poll_s=0.5)
    _say(f"relayed stream: {watch.relay_bytes} bytes")
    page.wait_for_timeout(3000)  # the viewer draws what it got
    return {"shot": _shot(page, shot, 120_000), "soc": soc, "torque": torque,
            "relay_status": watch.relay_status, "relay_bytes": watch.relay_bytes,
            "blocked": watch.blocked, "error_pages": watch.error_pages,
            "cookie_secure": [c["secure"] for c in page.context.cookies()]}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--origin", required=True)
    ap.add_argument("--login-url", required=True)
    ap.add_argument("--bench", required=True)
    ap.add_argument("--spki", required=True, help="base64 sha256 of the backend's public key")
    ap.add_argument("--shot", required=True)
    a = ap.parse_args()
    with sync_playwright() as pw:
        browser = pw.chromium.launch(
            executable_path=CHROMIUM, headless=True,
            args=[*BASE_ARGS, *SWIFTSHADER_ARGS, f"--ignore-certificate-errors-spki-list={a.spki}"])
        try:
            page = browser.new_context(viewport={"width": 1280, "height": 720}).new_page()
            page.set_default_timeout(30_000)
            try:
                out = drive(page, a.origin, a.login_url, a.bench, a.shot)
            except BaseException as exc:
                _say(f"failed: {exc!r}"[:2000])
                _say("state {!r}, tiles {}".format(
                    page.locator("#state").inner_text(timeout=5000),
                    {c: tile(page, c) for c in ("soc", "speed_mps", "em_torque_nm",
                                                "ice_torque_nm")}))
                _say(_shot(page, a.shot.replace(".png", "-failure.png"), 20_000))
                raise
        finally:
            browser.close()
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
