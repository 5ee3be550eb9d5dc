"""What the trust tests share: the real backend (TestClient, SQLite, ZenohLink on loopback) with
the real worker on the virtual bench, and a plain zenoh session with no credentials that
connects to both, as an attacker on the bench network would."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import yaml  # type: ignore[import-untyped]
import zenoh
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.zenoh_identity import BACKEND_IDENTITY, credentials_dir
from realtime_worker.io import zenoh_auth
from realtime_worker.io.zenoh_config import ZenohSettings, build_config
from tests.backend.conftest import REAL_BENCH, Backend, make_settings
from tests.helpers import free_port, wait_for

B = REAL_BENCH
# A long cycle at real-time pace: the run is active for as long as a test needs it.
LONG_RUN = {"cycle": "wltc_class3b", "vehicle": "golf_gte_p2", "pace": "realtime"}


@contextmanager
def real_stack(tmp_path: Path, **settings: Any) -> Iterator[Backend]:
    """Backend + real worker; the worker stops with the block, whatever happens."""
    port = free_port()
    config = make_settings(tmp_path, port, **settings)
    with TestClient(create_app(config)) as client:
        b = Backend(client, config, port)
        try:
            # up to 90 s to come up: its start took 27 s on this shared machine under load
            b.start_real_worker(max_s=240.0, up_s=90.0)
            yield b
        finally:
            b.stop_workers()


@contextmanager
def plain_session(b: Backend) -> Iterator[Any]:
    """A zenoh session connected to the backend and to the worker (peers do not route for
    each other: it hears the worker's own publications, the backend hears it). It holds the
    backend identity (what every zenoh message may carry once in): the forgeries tested here
    are those of a process that got credentials, not of an anonymous one (refused at connect,
    tests/security/test_zauth_links.py)."""
    cfg_path = Path(b.settings.data_dir).parent / f"bench-{len(b.procs) - 1}.yaml"
    worker_listen = yaml.safe_load(cfg_path.read_text())["zenoh"]["listen"]
    session = zenoh.open(build_config(ZenohSettings(
        connect=(f"tcp/127.0.0.1:{b.zenoh_port}", *worker_listen),
        listen=(f"tcp/127.0.0.1:{free_port()}",),
        **zenoh_auth.identity_settings(credentials_dir(b.settings) / BACKEND_IDENTITY))))
    try:
        yield session
    finally:
        session.close()


def publisher(session: Any, key: str) -> Any:
    """A publisher on ``key`` once the backend's subscriber is reachable."""
    pub = session.declare_publisher(key)
    wait_for(lambda: bool(getattr(pub.matching_status, "matching", pub.matching_status)),
             10.0, f"a subscriber for {key}")
    return pub


def run_of(b: Backend, run_id: str) -> dict[str, Any]:
    r = b.client.get(f"/api/runs/{run_id}", headers=b.viewer)
    assert r.status_code == 200, r.text
    out: dict[str, Any] = r.json()
    return out


def start_run(b: Backend, headers: dict[str, str], spec: dict[str, Any]) -> str:
    r = b.client.post(f"/api/benches/{B}/runs", headers=headers, json=spec)
    assert r.status_code == 201, r.text
    run_id: str = r.json()["id"]
    wait_for(lambda: run_of(b, run_id)["status"] == "running", 20.0, "run running")
    return run_id
