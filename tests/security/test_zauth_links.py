"""Zenoh authentication and access control with real sessions, the real worker process and the
backend app: anonymous and wrong-password clients are refused at connect; an authenticated
identity that is not a backend cannot command a bench nor forge its status; the worker's own
listen port serves backends only; the authenticated worker runs end to end with the backend."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh

from realtime_worker import contract as c
from tests.backend.conftest import REAL_BENCH, Backend, free_port, short_cycle_csv, wait_for
from tests.security.zauth_stack import WORKER, as_identity, raw_config, worker_zenoh

pytestmark = pytest.mark.timeout(120)


def _refused(endpoint: str, user: str | None = None, password: str | None = None) -> bool:
    try:
        s = zenoh.open(raw_config(endpoint, user, password))
    except zenoh.ZError:
        return True
    s.close()
    return False


def _rpc_replies(s: Any, method: c.RpcMethod, args: dict[str, Any]) -> list[Any]:
    """Replies to a raw rpc query (the payload as a hand-written client would send it)."""
    payload = json.dumps({"caller": "operator1", "args": args}).encode()
    return [r for r in s.get(c.rpc_key(REAL_BENCH, method), payload=payload, timeout=1.5)]


def test_anonymous_and_wrong_password_refused_at_connect(auth_backend: Backend) -> None:
    b = auth_backend
    ep = f"tcp/127.0.0.1:{b.zenoh_port}"
    user, password = as_identity(b.creds, "backend")  # type: ignore[attr-defined]
    assert _refused(ep)
    assert _refused(ep, user, password + "x")
    assert _refused(ep, "nobody", password)
    assert not _refused(ep, user, password)


def test_authenticated_worker_end_to_end_and_other_identities_refused(
        auth_backend: Backend) -> None:
    b = auth_backend
    creds: Path = b.creds  # type: ignore[attr-defined]
    wport = free_port()
    b.start_real_worker(zenoh=worker_zenoh(b, listen=[f"tcp/127.0.0.1:{wport}"]))
    r = b.client.get(f"/api/benches/{REAL_BENCH}/params", headers=b.viewer)
    assert r.status_code == 200, r.text
    b.upload_cycle("short8", short_cycle_csv(8))
    r = b.client.post(f"/api/benches/{REAL_BENCH}/runs", headers=b.operator,
                      json={"cycle": "short8", "vehicle": "golf_gte_p2",
                            "pace": "accelerated"})
    assert r.status_code == 201, r.text
    run_id = r.json()["id"]
    wait_for(lambda: b.client.get(f"/api/runs/{run_id}", headers=b.viewer).json()["status"]
             == "finished", 40.0, "authenticated run finished")

    backend_ep = f"tcp/127.0.0.1:{b.zenoh_port}"
    worker_ep = f"tcp/127.0.0.1:{wport}"
    # The worker's own port takes backends only: not anonymous, not another bench's worker.
    assert _refused(worker_ep)
    assert _refused(worker_ep, *as_identity(creds, "worker-other"))
    assert not _refused(worker_ep, *as_identity(creds, "backend"))

    seen: list[bytes] = []
    observer = zenoh.open(raw_config(backend_ep, *as_identity(creds, "backend")))
    sub = observer.declare_subscriber(f"hevbench/{REAL_BENCH}/status",
                                      lambda s: seen.append(s.payload.to_bytes()))
    try:
        wait_for(lambda: seen, 10.0, "the real worker's status through the backend")
        # Valid identities that are not backends: another bench's worker and this bench's own.
        for who in ("worker-other", WORKER):
            s = zenoh.open(raw_config(backend_ep, *as_identity(creds, who)))
            try:
                for method, args in ((c.RpcMethod.ABORT, {"reason": "forged"}),
                                     (c.RpcMethod.SET_PARAMS, {"values": {"soc_target": 0.9}}),
                                     (c.RpcMethod.START, {"spec": {"cycle": "nedc"}})):
                    assert _rpc_replies(s, method, args) == [], (who, method)
                assert [r for r in s.get(c.run_manifest_key(REAL_BENCH, run_id),
                                         timeout=1.5)] == [], who
                if who != WORKER:
                    s.put(c.status_key(REAL_BENCH), b"forged-" + who.encode())
                time.sleep(0.5)
            finally:
                s.close()
        assert not [p for p in seen if p.startswith(b"forged")]
        # The backend itself still queries the bench and reads its runs.
        assert _rpc_replies(observer, c.RpcMethod.GET_PARAMS, {}), "a backend gets replies"
        ok = [r for r in observer.get(c.run_manifest_key(REAL_BENCH, run_id), timeout=3.0)
              if r.ok is not None]
        assert ok, "a backend identity reads the run manifest"
    finally:
        sub.undeclare()
        observer.close()
