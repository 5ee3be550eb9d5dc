"""Browser protections of the real app: CSP and anti-framing headers on every response, and
the Origin/Host check on state-changing requests and the WebSocket (cross-site requests
refused; with auth disabled, a Host that is not loopback refused: DNS rebinding)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from backend.app import create_app
from tests.backend.conftest import Backend, backend, make_settings  # noqa: F401
from tests.helpers import free_port

pytestmark = pytest.mark.timeout(120)
PW = "secret-pass"
LOGIN = {"username": "vera", "password": PW}


def test_every_response_carries_csp_and_anti_framing(backend: Backend) -> None:  # noqa: F811
    c = backend.client
    for path, code in (("/", 200), ("/js/app.js", 200), ("/api/health", 200),
                       ("/api/benches", 401), ("/api/nothing", 404), ("/docs", 200)):
        r = c.get(path)
        assert r.status_code == code, (path, r.status_code)
        csp = r.headers["content-security-policy"]
        assert "frame-ancestors 'self'" in csp and "default-src 'self'" in csp, (path, csp)
        assert "object-src 'none'" in csp and "base-uri 'none'" in csp
        assert r.headers["x-frame-options"] == "SAMEORIGIN", path
        assert r.headers["x-content-type-options"] == "nosniff", path
        assert r.headers["referrer-policy"] == "no-referrer", path
    console = c.get("/").headers["content-security-policy"]
    assert "script-src 'self';" in console  # no inline script on the console
    assert "'unsafe-inline'" in c.get("/docs").headers["content-security-policy"]


def test_cross_site_requests_are_refused(backend: Backend) -> None:  # noqa: F811
    c = backend.client
    r = c.post("/api/auth/login", json=LOGIN, headers={"Origin": "http://evil.example"})
    assert r.status_code == 403 and "Origin 'http://evil.example' is not this site" in \
        r.json()["detail"], r.text
    r = c.post("/api/benches/b1/lock", headers={**backend.operator,
                                                "Origin": "http://testserver.evil.example"})
    assert r.status_code == 403, r.text
    # same origin, or no Origin (a script), passes
    assert c.post("/api/auth/login", json=LOGIN,
                  headers={"Origin": "http://testserver"}).status_code == 200
    assert c.post("/api/auth/login", json=LOGIN).status_code == 200
    # reading is not checked (a cross-site page cannot read the answer anyway)
    assert c.get("/api/health", headers={"Origin": "http://evil.example"}).status_code == 200
    token = backend.viewer["Authorization"].split()[1]
    with pytest.raises(WebSocketDisconnect) as closed:
        with c.websocket_connect(f"/api/benches/b1/live?token={token}",
                                 headers={"Origin": "http://evil.example"}) as ws:
            ws.receive_text()
    assert closed.value.code == 4403
    with c.websocket_connect(f"/api/benches/b1/live?token={token}",
                             headers={"Origin": "http://testserver"}) as ws:
        assert ws.receive_json()


@pytest.fixture
def open_backend(tmp_path: Path) -> Iterator[TestClient]:
    """Auth disabled (loopback only), one other origin allowed."""
    settings = make_settings(tmp_path, free_port(), auth_disabled=True,
                             allowed_origins=["http://console.lab:8000"])
    with TestClient(create_app(settings), base_url="http://127.0.0.1:8000") as client:
        yield client


def test_auth_disabled_needs_a_loopback_host(open_backend: TestClient) -> None:
    c = open_backend
    body = {"username": "nina", "password": PW, "role": "viewer"}
    r = c.post("/api/auth/users", json=body, headers={"Host": "rebound.evil.example:8000"})
    assert r.status_code == 403 and "is not a loopback name" in r.json()["detail"], r.text
    r = c.post("/api/auth/users", json=body, headers={"Origin": "http://evil.example"})
    assert r.status_code == 403, r.text
    r = c.post("/api/auth/users", json=body, headers={"Origin": "http://console.lab:8000"})
    assert r.status_code == 201, r.text
    for host in ("localhost:8000", "[::1]:8000"):
        r = c.patch("/api/auth/users/nina", json={"role": "operator"}, headers={"Host": host})
        assert r.status_code == 200, (host, r.text)
    with pytest.raises(WebSocketDisconnect) as closed:
        with c.websocket_connect("/api/benches/b1/live",
                                 headers={"Host": "rebound.evil.example:8000"}) as ws:
            ws.receive_text()
    assert closed.value.code == 4403
    with c.websocket_connect("/api/benches/b1/live", headers={"Host": "127.0.0.1:8000"}) as ws:
        assert ws.receive_json()
