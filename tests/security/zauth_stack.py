"""Authenticated zenoh for tests: a credentials folder, raw sessions as an attacker would open
them, and a backend (real app, real zenoh) whose zenoh identity is ``backend``.

``auth_backend`` (tests/security/conftest.py) gives a ``tests.backend.conftest.Backend`` whose
zenoh listener requires usrpwd credentials and applies the access control; start the real
worker with ``b.start_real_worker(zenoh=worker_zenoh(b))`` (identity ``worker-virtual``)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import zenoh
from fastapi.testclient import TestClient

from backend.app import create_app
from realtime_worker.io import zenoh_auth
from tests.backend.conftest import REAL_BENCH, Backend, free_port, make_settings

BACKEND = "backend"
WORKER = zenoh_auth.worker_identity(REAL_BENCH)


def make_identities(folder: Path, benches: tuple[str, ...] = (REAL_BENCH, "other"),
                    router: bool = False) -> Path:
    """Credentials of ``backend`` and of the workers of ``benches`` (+ a router) in ``folder``."""
    names = [BACKEND] + [zenoh_auth.worker_identity(b) for b in benches]
    zenoh_auth.init_credentials(folder, names + ([zenoh_auth.ROUTER] if router else []))
    return folder


def raw_config(connect: str, user: str | None = None, password: str | None = None,
               mode: str = "client", **tls: object) -> Any:
    """A plain zenoh config as any program on the network could write it (no hevbench
    policy): one connect endpoint, optional usrpwd, optional ``transport/link/tls`` keys."""
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("connect/endpoints", json.dumps([connect]))
    if mode != "client":
        cfg.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{free_port()}"]))
    if user is not None:
        cfg.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    for key, value in tls.items():
        cfg.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
    return cfg


def as_identity(folder: Path, name: str) -> tuple[str, str]:
    return zenoh_auth.read_credentials(folder / name / zenoh_auth.USRPWD_FILE)


def worker_zenoh(b: Backend, **changes: Any) -> dict[str, Any]:
    """The zenoh section of the real worker of ``auth_backend``: identity worker-virtual."""
    return {"identity": str(b.creds / WORKER), **changes}  # type: ignore[attr-defined]


@contextmanager
def authenticated_backend(tmp_path: Path, **settings: Any) -> Iterator[Backend]:
    creds = make_identities(tmp_path / "zenoh-credentials")
    port = free_port()
    s = make_settings(tmp_path, port, zenoh_identity=creds / BACKEND, **settings)
    with TestClient(create_app(s)) as client:
        b = Backend(client, s, port)
        b.creds = creds  # type: ignore[attr-defined]
        try:
            yield b
        finally:
            b.stop_workers()
