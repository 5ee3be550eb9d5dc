"""The Rerun viewer's live stream through the backend's origin: only logged-in users read it,
nobody writes into the recording through it, and Rerun itself listens on loopback only.

A real backend (uvicorn on loopback, rerun enabled: the real Rerun process) and a real Rerun
SDK client logging a recording into its proxy, as the bridge does; the relay is called the
way the web viewer calls it (gRPC-web over HTTP/1.1, the session cookie)."""

from __future__ import annotations

import contextlib
import struct
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import rerun as rr
import uvicorn
import yaml

from backend.app import create_app
from backend.repos import Role
from backend.routers.rerun_proxy import SERVICE
from backend.security import hash_password
from backend.settings import BindRefused, Settings, check_bind
from tests.helpers import free_port, wait_for

pytestmark = pytest.mark.timeout(120)
REPO = Path(__file__).resolve().parents[2]
PASSWORD = "secret-pass"
# An empty request message in gRPC-web framing (flag 0, length 0): what ReadMessages takes.
EMPTY_FRAME = b"\x00" + struct.pack(">I", 0)
GRPC_WEB = {"content-type": "application/grpc-web+proto", "x-grpc-web": "1"}


class Served:
    """The backend app under uvicorn on a loopback port (a real HTTP server: the relay's
    stream is long-lived, which a TestClient would wait out), users vera (viewer), otto
    (operator), ada (admin)."""

    def __init__(self, tmp: Path) -> None:
        self.port = free_port()
        self.settings = Settings(
            host="127.0.0.1", port=self.port, data_dir=tmp / "data",
            database_path=tmp / "data" / "hevbench.sqlite3", cycles_dir=REPO / "cycles",
            vehicles_dir=REPO / "configs" / "vehicles",
            zenoh_listen=[f"tcp/127.0.0.1:{free_port()}"], rerun_enabled=True,
            rerun_grpc_port=free_port(), rerun_web_port=free_port())
        self.url = f"http://127.0.0.1:{self.port}"
        self.app = create_app(self.settings)
        self.server = uvicorn.Server(uvicorn.Config(self.app, host="127.0.0.1", port=self.port,
                                                    log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, name="uvicorn", daemon=True)
        self.thread.start()
        wait_for(lambda: self.server.started, 60.0, "uvicorn started")
        repo = self.app.state.services.repo
        for name, role in (("vera", Role.viewer), ("otto", Role.operator), ("ada", Role.admin)):
            repo.add_user(name, role, hash_password(PASSWORD))

    @contextlib.contextmanager
    def session(self, user: str) -> Iterator[httpx.Client]:
        """A client holding `user`'s session cookie only (as the browser's viewer does)."""
        with httpx.Client(base_url=self.url, timeout=10.0) as c:
            r = c.post("/api/auth/login", json={"username": user, "password": PASSWORD})
            assert r.status_code == 200, r.text
            assert c.cookies, "login sets the session cookie"
            yield c

    def log_recording(self, recording_id: str, seconds: float = 2.0) -> rr.RecordingStream:
        """A recording in the Rerun proxy, logged by the Rerun SDK over loopback gRPC."""
        rec = rr.RecordingStream("hevbench", recording_id=recording_id)
        rec.set_sinks(rr.GrpcSink(self.settings.rerun_grpc_url))
        for i in range(int(seconds * 100)):
            rec.set_time("model_time", duration=i * 0.01)
            rec.log("/soc/soc", rr.Scalars(60.0 + 0.01 * i))
        rec.flush()
        return rec

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=30)


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    s = Served(tmp_path_factory.mktemp("viewer-relay"))
    try:
        yield s
    finally:
        s.stop()


def read_stream(client: httpx.Client, until: bytes, limit_s: float = 20.0
                ) -> tuple[int, dict[str, str], bytes]:
    """POST ReadMessages through the relay, as the web viewer does, and read the stream until
    `until` appears in it (or `limit_s`). Returns status, headers and the bytes read."""
    got = b""
    deadline = time.monotonic() + limit_s
    with client.stream("POST", f"/{SERVICE}/ReadMessages", content=EMPTY_FRAME,
                       headers=GRPC_WEB, timeout=httpx.Timeout(10.0, read=limit_s)) as r:
        if r.status_code != 200:
            r.read()
            return r.status_code, dict(r.headers), r.content
        for chunk in r.iter_raw():
            got += chunk
            if until in got or time.monotonic() > deadline:
                break
        return r.status_code, dict(r.headers), got


def test_anonymous_relay_is_401(served: Served) -> None:
    with httpx.Client(base_url=served.url, timeout=10.0) as anon:
        for method in ("ReadMessages", "WriteMessages"):
            r = anon.post(f"/{SERVICE}/{method}", content=EMPTY_FRAME, headers=GRPC_WEB)
            assert r.status_code == 401, (method, r.status_code, r.text)
        anon.cookies.set("hevbench_session", "not-a-session")
        r = anon.post(f"/{SERVICE}/ReadMessages", content=EMPTY_FRAME, headers=GRPC_WEB)
        assert r.status_code == 401, r.text


def test_viewer_reads_the_live_recording_through_the_relay(served: Served) -> None:
    """A viewer-role session streams the recording (the history, then what is logged while the
    stream is open), nothing buffered: bytes arrive while the response is still open."""
    served.log_recording("relay-history")
    with served.session("vera") as vera:
        status, headers, body = read_stream(vera, b"relay-history")
    assert status == 200, body[:300]
    assert headers["content-type"].startswith("application/grpc-web")
    assert b"relay-history" in body and len(body) > 1000, len(body)
    assert not any(k.startswith("access-control-") for k in headers), headers

    # live: logged after the stream opened, read from the same open response
    got: list[bytes] = []
    opened = threading.Event()

    def reader() -> None:
        with served.session("vera") as c, c.stream(
                "POST", f"/{SERVICE}/ReadMessages", content=EMPTY_FRAME, headers=GRPC_WEB,
                timeout=httpx.Timeout(10.0, read=20.0)) as r:
            opened.set()
            for chunk in r.iter_raw():
                got.append(chunk)
                if b"relay-live" in b"".join(got):
                    return

    t = threading.Thread(target=reader, daemon=True)
    t.start()
    assert opened.wait(15.0)
    time.sleep(0.5)
    served.log_recording("relay-live", seconds=1.0)
    t.join(timeout=20.0)
    assert b"relay-live" in b"".join(got), "the open stream carried the new recording"


def test_write_methods_are_refused_for_every_role(served: Served) -> None:
    """No session can log into the recording through the relay (a fake alarm), nor read the
    proxy's tables: only ReadMessages is relayed."""
    for user in ("vera", "otto", "ada"):
        with served.session(user) as c:
            for method in ("WriteMessages", "WriteTable", "ReadTables"):
                r = c.post(f"/{SERVICE}/{method}", content=EMPTY_FRAME, headers=GRPC_WEB)
                assert r.status_code == 403, (user, method, r.status_code)
                assert f"{method} is not relayed" in r.json()["detail"]
                assert r.headers["grpc-status"] == "7"  # PERMISSION_DENIED for gRPC clients
    # other Rerun services are not routed at all
    with served.session("ada") as c:
        r = c.post("/rerun.cloud.v1alpha1.RerunCloudService/WriteTable", content=EMPTY_FRAME,
                   headers=GRPC_WEB)
        assert r.status_code in (404, 405), r.status_code


def test_stream_ends_when_the_session_does(served: Served) -> None:
    """A logout ends an open viewer stream within about a second (like the live WebSocket)."""
    served.log_recording("relay-logout", seconds=0.5)
    ended = threading.Event()
    opened = threading.Event()
    vera = httpx.Client(base_url=served.url, timeout=10.0)
    assert vera.post("/api/auth/login",
                     json={"username": "vera", "password": PASSWORD}).status_code == 200
    cookie = dict(vera.cookies)

    def reader() -> None:
        with httpx.Client(base_url=served.url, cookies=cookie) as c, c.stream(
                "POST", f"/{SERVICE}/ReadMessages", content=EMPTY_FRAME, headers=GRPC_WEB,
                timeout=httpx.Timeout(10.0, read=30.0)) as r:
            assert r.status_code == 200
            opened.set()
            for _ in r.iter_raw():
                pass
        ended.set()

    t = threading.Thread(target=reader, daemon=True)
    t.start()
    assert opened.wait(15.0)
    time.sleep(1.5)
    assert not ended.is_set(), "the stream stays open while the session is valid"
    assert vera.post("/api/auth/logout").status_code == 200
    assert ended.wait(5.0), "the stream ended after logout"
    vera.close()


def test_rerun_listens_on_loopback_only(served: Served) -> None:
    pid = served.app.state.services.bridge.server.proc.pid
    listening = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True).stdout
    mine = [line.split()[3] for line in listening.splitlines() if f"pid={pid}," in line]
    ports = {served.settings.rerun_grpc_port, served.settings.rerun_web_port}
    assert {int(a.rsplit(":", 1)[1]) for a in mine} == ports, mine
    assert all(a.startswith("127.0.0.1:") for a in mine), mine
    # and it cannot be configured otherwise
    with pytest.raises(BindRefused, match="no authentication"):
        check_bind(Settings(rerun_bind="0.0.0.0"))
    check_bind(Settings(rerun_bind="0.0.0.0", rerun_enabled=False))


def test_compose_publishes_no_rerun_port() -> None:
    compose: dict[str, Any] = yaml.safe_load((REPO / "docker-compose.yml").read_text())
    backend = compose["services"]["backend"]
    published = [str(p) for p in backend.get("ports", [])]
    assert not any("9876" in p or "9090" in p for p in published), published
    env = backend.get("environment", {})
    assert env.get("HEVBENCH_RERUN_BIND", "127.0.0.1") in ("127.0.0.1", "localhost"), env
