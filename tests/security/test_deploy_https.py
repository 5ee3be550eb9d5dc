"""The backend serving HTTPS itself (HEVBENCH_TLS_CERT / HEVBENCH_TLS_KEY): `python -m backend`
with a certificate from `credentials certs` answers HTTPS only, checks against the CA, prints
an https first-login link and sets a Secure session cookie; a half or broken setting is refused
at start with a message naming it."""

from __future__ import annotations

import os
import re
import ssl
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from backend.launcher import settings_env
from realtime_worker.io import zenoh_auth
from tests.backend.conftest import REPO, make_settings
from tests.helpers import backend_healthy, free_port, wait_for

pytestmark = pytest.mark.timeout(180)  # each start imports the backend: slow on a busy machine


def _env(tmp: Path, **extra: str) -> dict[str, str]:
    settings = make_settings(tmp, free_port(), port=free_port())
    return {**os.environ, **settings_env(settings), "PYTHONPATH": str(REPO), **extra}


def test_https_only_secure_cookie_and_https_link(tmp_path: Path) -> None:
    cert = zenoh_auth.make_certificates(tmp_path / "creds", "backend", ["127.0.0.1"])
    env = _env(tmp_path, HEVBENCH_TLS_CERT=str(cert / "cert.pem"),
               HEVBENCH_TLS_KEY=str(cert / "key.pem"))
    log = tmp_path / "backend.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen([sys.executable, "-m", "backend"], env=env, cwd=tmp_path,
                                stdout=out, stderr=subprocess.STDOUT)
    try:
        link = wait_for(lambda: re.search(r"\S+/#/login\?token=(\S+)", log.read_text())
                        or proc.poll(), 90.0, "the first-login link")
        assert proc.poll() is None, log.read_text()
        port = env["HEVBENCH_PORT"]
        assert link[0].startswith(f"https://127.0.0.1:{port}/"), link[0]
        ca = ssl.create_default_context(cafile=str(cert / "ca.pem"))
        with httpx.Client(base_url=f"https://127.0.0.1:{port}", verify=ca) as c:
            # the link is logged during app start-up, before uvicorn listens: refused until then
            wait_for(lambda: backend_healthy(f"https://127.0.0.1:{port}", verify=ca), 60.0,
                     "HTTPS health")
            r = c.get("/api/auth/token", params={"token": link[1]})
            assert r.status_code == 200, r.text
            assert "Secure" in r.headers["set-cookie"], r.headers["set-cookie"]
        with pytest.raises(httpx.HTTPError):  # a certificate the CA did not sign is refused
            httpx.get(f"https://127.0.0.1:{port}/api/health", verify=True, timeout=5)
        with pytest.raises(httpx.HTTPError):  # no plain HTTP on the port
            httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=5)
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def test_half_or_broken_tls_setting_is_refused(tmp_path: Path) -> None:
    cert = zenoh_auth.make_certificates(tmp_path / "creds", "backend", ["127.0.0.1"])
    other = zenoh_auth.make_certificates(tmp_path / "creds", "router", ["127.0.0.1"])
    for extra, says in (
            ({"HEVBENCH_TLS_CERT": str(cert / "cert.pem")}, "go together"),
            ({"HEVBENCH_TLS_CERT": str(cert / "cert.pem"),
              "HEVBENCH_TLS_KEY": str(other / "key.pem")}, "key"),
            ({"HEVBENCH_TLS_CERT": str(tmp_path / "none.pem"),
              "HEVBENCH_TLS_KEY": str(cert / "key.pem")}, "none.pem")):
        r = subprocess.run([sys.executable, "-m", "backend"], env=_env(tmp_path, **extra),
                           cwd=tmp_path, capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and says in r.stderr, (extra, r.stderr[-2000:])
        assert "Traceback" not in r.stderr
