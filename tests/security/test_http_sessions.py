"""Sessions, against the real app and SQLite (and a real `python -m backend` for its log): a
password change needs the current password and ends the user's other sessions; an admin
ends a user's sessions (and disables accounts); the Secure cookie setting; no session or
one-time token in uvicorn's access or WebSocket log lines."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from websockets.sync.client import connect

from backend.app import create_app
from backend.launcher import settings_env
from tests.backend.conftest import REPO, Backend, backend, make_settings  # noqa: F401
from tests.helpers import backend_healthy, free_port, wait_for

pytestmark = pytest.mark.timeout(180)

PW = "secret-pass"


def _login(b: Backend, name: str, password: str = PW) -> dict[str, str]:
    r = b.client.post("/api/auth/login", json={"username": name, "password": password})
    b.client.cookies.clear()
    assert r.status_code == 200, r.text
    return {"Authorization": f"Bearer {r.json()['token']}"}


def _me(b: Backend, headers: dict[str, str]) -> int:
    return int(b.client.get("/api/auth/me", headers=headers).status_code)


def test_password_change_needs_the_current_password_and_ends_other_sessions(
        backend: Backend) -> None:  # noqa: F811
    c, here = backend.client, backend.operator
    elsewhere = _login(backend, "otto")
    r = c.post("/api/auth/password", headers=here, json={"new_password": "otto-new-pass"})
    assert r.status_code == 422 and "current_password" in r.json()["detail"], r.text
    r = c.post("/api/auth/password", headers=here,
               json={"new_password": "otto-new-pass", "current_password": "not-it"})
    assert r.status_code == 403 and "current_password is wrong" in r.json()["detail"], r.text
    assert _me(backend, elsewhere) == 200  # refused changes end nothing
    r = c.post("/api/auth/password", headers=here,
               json={"new_password": "otto-new-pass", "current_password": PW})
    assert r.status_code == 200 and "1 other session(s) ended" in r.json()["message"], r.text
    assert _me(backend, here) == 200
    assert _me(backend, elsewhere) == 401
    assert _login(backend, "otto", "otto-new-pass")
    r = c.post("/api/auth/login", json={"username": "otto", "password": PW})
    assert r.status_code == 401


def test_wrong_current_passwords_are_throttled(backend: Backend) -> None:  # noqa: F811
    codes = [backend.client.post("/api/auth/password", headers=backend.viewer,
                                 json={"new_password": "vera-new-pass",
                                       "current_password": f"guess-{i}"}).status_code
             for i in range(7)]
    assert codes == [403] * 5 + [429] * 2, codes


def test_admin_ends_a_users_sessions(backend: Backend) -> None:  # noqa: F811
    c = backend.client
    second = _login(backend, "otto")
    r = c.delete("/api/auth/users/otto/sessions", headers=backend.admin)
    assert r.status_code == 200 and "2 session(s) of 'otto' ended" in r.json()["message"], r.text
    assert _me(backend, backend.operator) == 401 and _me(backend, second) == 401
    assert _me(backend, _login(backend, "otto")) == 200  # the account itself stays usable
    assert c.delete("/api/auth/users/otto/sessions", headers=backend.operator2).status_code == 403
    r = c.delete("/api/auth/users/admin/sessions", headers=backend.admin)
    assert r.status_code == 409 and "your own account" in r.json()["detail"]
    assert c.delete("/api/auth/users/nobody/sessions", headers=backend.admin).status_code == 404
    # disabling ends them too, and the account cannot log in
    olga = backend.operator2
    assert c.patch("/api/auth/users/olga", headers=backend.admin,
                   json={"disabled": True}).status_code == 200
    assert _me(backend, olga) == 401
    r = c.post("/api/auth/login", json={"username": "olga", "password": PW})
    assert r.status_code == 403 and "disabled" in r.json()["detail"]


def _cookie_header(client: Any) -> str:
    r = client.post("/api/auth/login", json={"username": "vera", "password": PW})
    assert r.status_code == 200, r.text
    return str(r.headers["set-cookie"])


def test_session_cookie_is_secure_when_set(backend: Backend, tmp_path: Path) -> None:  # noqa: F811
    plain = _cookie_header(backend.client)
    assert "HttpOnly" in plain and "SameSite=strict" in plain and "Secure" not in plain
    settings = make_settings(tmp_path / "tls", free_port(), cookie_secure=True)
    with TestClient(create_app(settings)) as client:
        Backend(client, settings, 0)
        cookie = _cookie_header(client)
    assert "Secure" in cookie and "HttpOnly" in cookie, cookie


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[str, list[str], str]]:
    """`python -m backend` on an empty database: its URL, its output lines as they come,
    and the first-login token it printed."""
    settings = make_settings(tmp_path, free_port(), port=free_port())
    env = {**os.environ, **settings_env(settings), "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "backend"], env=env, cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    assert proc.stdout is not None
    out = proc.stdout  # uvicorn's access log (stdout) and the rest (stderr), in order
    reader = threading.Thread(target=lambda: lines.extend(iter(out.readline, "")),
                              daemon=True)
    reader.start()
    try:
        url = wait_for(lambda: next((ln.strip() for ln in lines if "token=" in ln), None),
                       30.0, "login URL on stderr")
        yield f"http://127.0.0.1:{settings.port}", lines, url.split("token=", 1)[1]
    finally:
        proc.terminate()
        proc.wait(timeout=15)
        reader.join(timeout=5)


def test_tokens_stay_out_of_the_access_log(served: tuple[str, list[str], str]) -> None:
    base, lines, one_time = served
    wait_for(lambda: backend_healthy(base), 30.0, "backend up")
    banner = len(lines)  # the first-login banner carries the one-time link by design
    r = httpx.get(f"{base}/api/auth/token", params={"token": one_time}, timeout=5)
    assert r.status_code == 200, r.text
    session = r.json()["token"]
    ws_url = base.replace("http://", "ws://") + f"/api/benches/b1/live?token={session}"
    with connect(ws_url, open_timeout=10) as ws:
        ws.recv(timeout=10)
    assert httpx.get(f"{base}/api/health", params={"token": session}, timeout=5).is_success

    def logged() -> str | None:
        text = "".join(lines[banner:])
        return text if "/api/health" in text else None

    log = wait_for(logged, 10.0, "access log lines")
    assert "GET /api/auth/token?token=*** HTTP/1.1" in log, log
    assert "WebSocket /api/benches/b1/live?token=***" in log, log
    assert one_time not in log and session not in log, log
