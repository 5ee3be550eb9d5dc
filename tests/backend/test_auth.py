"""Roles on every control endpoint, anonymous 401, the one-time token works once, bind rule."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import httpx
import pytest

from backend.app import create_app
from backend.launcher import settings_env
from backend.settings import BindRefused, Settings
from tests.backend.conftest import REPO, Backend, make_settings
from tests.helpers import backend_healthy, free_port, wait_for

pytestmark = pytest.mark.timeout(60)

CONTROL = [
    ("post", "/api/benches/b1/runs", {"cycle": "nedc"}),
    ("post", "/api/benches/b1/pause", None),
    ("post", "/api/benches/b1/resume", None),
    ("post", "/api/benches/b1/stop", None),
    ("post", "/api/benches/b1/abort", None),
    ("post", "/api/benches/b1/reset", None),
    ("post", "/api/benches/b1/lock", None),
    ("delete", "/api/benches/b1/lock", None),
    ("patch", "/api/benches/b1/params", {"values": {"soc_target": 0.5}}),
    ("delete", "/api/runs/some-run?confirm=some-run", None),
    ("delete", "/api/cycles/mine", None),
    ("post", "/api/auth/users", {"username": "eve", "password": "12345678", "role": "admin"}),
]
READ = ["/api/benches", "/api/benches/b1", "/api/benches/b1/params", "/api/cycles",
        "/api/runs", "/api/benches/b1/audit", "/api/auth/me"]


def test_viewer_forbidden_and_anonymous_unauthorised(backend: Backend) -> None:
    backend.start_worker()
    c = backend.client
    audit_before = c.get("/api/benches/b1/audit", headers=backend.viewer).json()
    for method, url, body in CONTROL:
        kw = {"json": body} if body is not None else {}
        r = c.request(method, url, headers=backend.viewer, **kw)
        assert r.status_code == 403, (method, url, r.status_code, r.text)
        r = c.request(method, url, **kw)
        assert r.status_code == 401, (method, url, r.status_code)
    r = c.post("/api/cycles", headers=backend.viewer, data={"name": "x"},
               files={"file": ("x.csv", b"time_s,speed_kmh\n0,0\n1,1\n")})
    assert r.status_code == 403
    for url in READ:
        assert c.get(url).status_code == 401, url
        assert c.get(url, headers=backend.viewer).status_code == 200, url
    # nothing changed: no run, no audit entry, bench idle
    assert c.get("/api/runs", headers=backend.viewer).json()["total"] == 0
    assert c.get("/api/benches/b1/audit", headers=backend.viewer).json() == audit_before
    assert backend.bench("b1")["status"]["state"] == "idle"


def test_one_time_token_works_once(backend: Backend) -> None:
    r = backend.client.get("/api/auth/token", params={"token": backend.one_time_token})
    assert r.status_code == 401 and "already used" in r.json()["detail"]
    me = backend.client.get("/api/auth/me", headers=backend.admin).json()
    assert me == {"username": "admin", "role": "admin"}


def test_login_logout_cookie(backend: Backend) -> None:
    c = backend.client
    assert c.post("/api/auth/login", json={"username": "otto", "password": "nope"}
                  ).status_code == 401
    assert c.post("/api/auth/login", json={"username": "ghost", "password": "nope"}
                  ).status_code == 401
    r = c.post("/api/auth/login", json={"username": "otto", "password": "secret-pass"})
    assert r.status_code == 200
    assert c.get("/api/auth/me").json()["username"] == "otto"  # via cookie
    assert c.post("/api/auth/logout").status_code == 200
    c.cookies.clear()
    token = r.json()["token"]
    assert c.get("/api/auth/me", headers={"Authorization": f"Bearer {token}"}
                 ).status_code == 401


def test_websocket_needs_auth(backend: Backend) -> None:
    from starlette.websockets import WebSocketDisconnect

    with pytest.raises(WebSocketDisconnect) as err:
        with backend.client.websocket_connect("/api/benches/b1/live") as ws:
            ws.receive_json()
    assert err.value.code == 4401


def test_command_rate_limit() -> None:
    from backend.deps import RateLimiter

    limiter = RateLimiter(rate_per_s=1e-6, burst=3)
    assert [limiter.allow("otto") for _ in range(4)] == [True, True, True, False]
    assert limiter.allow("olga")  # per user


def test_openapi_has_a_response_model_on_every_route(backend: Backend) -> None:
    spec = backend.client.get("/openapi.json").json()
    for path, ops in spec["paths"].items():
        for method, op in ops.items():
            ok = op["responses"].get("200") or op["responses"].get("201") or \
                op["responses"].get("202")
            assert ok and ok.get("content"), (method, path)


def test_non_loopback_without_auth_is_refused(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(BindRefused, match="auth is disabled"):
        create_app(Settings(host="0.0.0.0", auth_disabled=True, data_dir=tmp_path))
    create_app(Settings(host="127.0.0.1", auth_disabled=True, data_dir=tmp_path))


def test_first_start_prints_admin_login_url_that_works_once(tmp_path: Path) -> None:
    """`python -m backend` on an empty database: the printed message and the code agree."""
    settings = make_settings(tmp_path, free_port(), port=free_port())
    env = {**os.environ, **settings_env(settings), "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "backend"], env=env, cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    assert proc.stderr is not None
    stderr = proc.stderr
    reader = threading.Thread(target=lambda: lines.extend(iter(stderr.readline, "")),
                              daemon=True)
    reader.start()
    try:
        url = wait_for(lambda: next((ln.strip() for ln in lines if "token=" in ln), None),
                       30.0, "login URL on stderr")
        text = "".join(lines)
        assert "created the account 'admin' (role admin" in text and "works once" in text
        assert url.startswith(f"http://127.0.0.1:{settings.port}/#/login?token=")
        token = url.split("token=", 1)[1]
        base = f"http://127.0.0.1:{settings.port}"
        wait_for(lambda: backend_healthy(base), 30.0, "backend up")
        r = httpx.get(f"{base}/api/auth/token", params={"token": token}, timeout=5)
        assert r.status_code == 200, r.text
        me = httpx.get(f"{base}/api/auth/me", timeout=5,
                       headers={"Authorization": f"Bearer {r.json()['token']}"}).json()
        assert me == {"username": "admin", "role": "admin"}
        r = httpx.get(f"{base}/api/auth/token", params={"token": token}, timeout=5)
        assert r.status_code == 401
    finally:
        proc.terminate()
        proc.wait(timeout=15)
        reader.join(timeout=5)
