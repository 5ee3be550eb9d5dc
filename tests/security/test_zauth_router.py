"""A site router (a zenoh session in router mode) between the backend and the real worker, over
mutual TLS with usrpwd: the backend sees the worker and commands it through the router; the
bench YAML takes ``mode: client``; a client without a certificate, or with one but without a
password, is refused; another identity cannot command the bench through the router."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from fastapi.testclient import TestClient

from backend.app import create_app
from realtime_worker import contract as c
from realtime_worker.io import zenoh_auth
from realtime_worker.io.zenoh_config import ZenohSettings, build_config
from tests.backend.conftest import REAL_BENCH, Backend, free_port, make_settings, wait_for
from tests.security.zauth_stack import WORKER, as_identity, make_identities, raw_config

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def pki(tmp_path: Path) -> Path:
    creds = make_identities(tmp_path / "creds", router=True)
    for name in ("router", "backend", WORKER, "worker-other"):
        zenoh_auth.make_certificates(creds, name, ["127.0.0.1", "localhost"])
    return creds


@pytest.fixture
def router(pki: Path) -> Iterator[str]:
    ep = f"tls/127.0.0.1:{free_port()}"
    s = ZenohSettings(mode="router", listen=(ep,),
                      **zenoh_auth.identity_settings(pki / "router"))  # type: ignore[arg-type]
    session = zenoh.open(build_config(s))
    try:
        yield ep
    finally:
        session.close()


def _tls(pki: Path, name: str | None) -> dict[str, object]:
    out: dict[str, object] = {"root_ca_certificate": str(pki / "ca" / "ca.pem")}
    if name is not None:  # a client certificate signed by the site's CA
        d = pki / name
        out.update(connect_certificate=str(d / "cert.pem"),
                   connect_private_key=str(d / "key.pem"), enable_mtls=True)
    return out


def _opens(ep: str, user: str | None, password: str | None, **tls: object) -> bool:
    try:
        zenoh.open(raw_config(ep, user, password, **tls)).close()
    except zenoh.ZError:
        return False
    return True


def test_tls_router_refuses_clients_without_certificate_or_password(pki: Path,
                                                                     router: str) -> None:
    user, password = as_identity(pki, "backend")
    assert not _opens(router, user, password, **_tls(pki, None))  # no client certificate
    assert not _opens(router, None, None, **_tls(pki, "backend"))  # certificate, no password
    assert not _opens(router.replace("tls/", "tcp/"), user, password)  # plain TCP
    assert _opens(router, user, password, **_tls(pki, "backend"))


def test_backend_sees_and_commands_the_worker_through_the_router(
        tmp_path: Path, pki: Path, router: str) -> None:
    settings = make_settings(tmp_path, free_port(), zenoh_mode="client",
                             zenoh_connect=[router], zenoh_identity=pki / "backend")
    with TestClient(create_app(settings)) as client:
        b = Backend(client, settings, 0)
        try:
            b.start_real_worker(zenoh={"mode": "client", "connect": [router],
                                       "identity": str(pki / WORKER)})
            r = client.get(f"/api/benches/{REAL_BENCH}/params", headers=b.viewer)
            assert r.status_code == 200, r.text
            assert client.get("/api/health").json()["benches_alive"] == 1
            # another bench's worker, authenticated, gets no reply through the router
            s = zenoh.open(raw_config(router, *as_identity(pki, "worker-other"),
                                      **_tls(pki, "worker-other")))
            try:
                payload = json.dumps({"caller": "operator1", "args": {}}).encode()
                assert [r for r in s.get(c.rpc_key(REAL_BENCH, c.RpcMethod.GET_PARAMS),
                                         payload=payload, timeout=1.5)] == []
            finally:
                s.close()
            b.stop_workers()
            wait_for(lambda: not b.bench(REAL_BENCH).get("alive"), 10.0, "worker gone")
        finally:
            b.stop_workers()
