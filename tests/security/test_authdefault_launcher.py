"""`make run`'s zenoh is authenticated by default: the launcher (as the Makefile calls it, a
worker command after ``--``, free ports, a fresh data dir, no credentials configured) makes the
backend's and the worker's credentials at first start (0600, kept on restart), hands the
worker its own identity folder only, and the backend's zenoh port gives an anonymous program
nothing. A worker or backend without credentials refuses to start unless told to run
unauthenticated on loopback."""

from __future__ import annotations

import json
import stat
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
import zenoh
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.launcher import launch
from backend.settings import Settings
from realtime_worker import contract as c
from realtime_worker.io import zenoh_auth
from tests.backend.conftest import REAL_BENCH, REPO, free_port
from tests.backend.test_launcher import _worker_config
from tests.helpers import wait_for
from tests.security.zauth_stack import raw_config

pytestmark = pytest.mark.timeout(180)

WORKER = zenoh_auth.worker_identity(REAL_BENCH)


def _settings(tmp: Path, zenoh_port: int, **changes: object) -> Settings:
    """The launcher's settings with nothing about zenoh credentials: the default path."""
    fields: dict[str, object] = dict(
        port=free_port(), data_dir=tmp / "data", database_path=tmp / "data" / "hevbench.sqlite3",
        cycles_dir=REPO / "cycles", vehicles_dir=REPO / "configs" / "vehicles",
        zenoh_listen=[f"tcp/127.0.0.1:{zenoh_port}"], rerun_enabled=False, auth_disabled=True)
    return Settings(**{**fields, **changes})  # type: ignore[arg-type]


def _anonymous_gets_nothing(endpoint: str) -> None:
    """A zenoh client without credentials is refused at connect; a peer without credentials
    (its open does not need the link) sees no status and gets no rpc reply."""
    with pytest.raises(zenoh.ZError):
        zenoh.open(raw_config(endpoint))
    s = zenoh.open(raw_config(endpoint, mode="peer"))
    seen: list[object] = []
    try:
        sub = s.declare_subscriber(c.wildcard(c.Topic.STATUS), seen.append)
        payload = json.dumps({"caller": "operator1", "args": {}}).encode()
        replies = [r for r in s.get(c.rpc_key(REAL_BENCH, c.RpcMethod.GET_PARAMS),
                                    payload=payload, timeout=2.0)]
        alive = [r for r in s.liveliness().get(c.wildcard(c.Topic.ALIVE), timeout=1.0)]
        time.sleep(1.0)  # the worker publishes its status several times a second
        sub.undeclare()
    finally:
        s.close()
    assert (replies, alive, seen) == ([], [], [])


def test_make_run_authenticates_zenoh_by_default(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PYTHONPATH", str(REPO))
    zenoh_port = free_port()
    settings = _settings(tmp_path, zenoh_port)
    worker_cmd = [sys.executable, "-m", "realtime_worker", "serve", "--config",
                  str(_worker_config(tmp_path, zenoh_port)), "--log-level", "WARNING"]
    creds = tmp_path / "data" / "zenoh"
    passwords: dict[str, str] = {}
    for start in ("first", "restart"):
        launched = launch(settings, [worker_cmd])
        try:
            health = f"{launched.url}/api/health"
            wait_for(lambda h=health: httpx.get(h, timeout=5).json().get("benches_alive") == 1,
                     30.0, f"bench alive ({start})")
            assert all(launched.alive().values()), launched.alive()
            worker_args = [str(a) for a in launched.procs[-1][1].args]  # type: ignore[union-attr]
            i = worker_args.index("--zenoh-identity")
            assert worker_args[i + 1] == str(creds / WORKER)  # its own folder only
            assert not any("backend" in Path(a).name for a in worker_args)
            _anonymous_gets_nothing(f"tcp/127.0.0.1:{zenoh_port}")
        finally:
            launched.stop()
        assert not any(launched.alive().values())
        for name in ("backend", WORKER):
            for f in (zenoh_auth.USRPWD_FILE, zenoh_auth.DICTIONARY_FILE):
                assert stat.S_IMODE((creds / name / f).stat().st_mode) == 0o600, (name, f)
            pw = (creds / name / zenoh_auth.USRPWD_FILE).read_text()
            assert passwords.setdefault(name, pw) == pw, f"{name}: password changed on {start}"


def test_plain_backend_makes_its_own_identity_and_insecure_is_loopback_only(
        tmp_path: Path) -> None:
    """`python -m backend` alone: authenticated by its own first-start credentials;
    HEVBENCH_ZENOH_INSECURE=loopback is refused off loopback."""
    port = free_port()
    with TestClient(create_app(_settings(tmp_path, port))):
        assert (tmp_path / "data" / "zenoh" / "backend" / zenoh_auth.USRPWD_FILE).is_file()
        with pytest.raises(zenoh.ZError):
            zenoh.open(raw_config(f"tcp/127.0.0.1:{port}"))
    with pytest.raises(ValueError, match="'tcp/192.0.2.1:7447' is off loopback"):
        create_app(_settings(tmp_path / "x", port, zenoh_insecure="loopback",
                             zenoh_connect=["tcp/192.0.2.1:7447"]))


def test_worker_refuses_to_serve_without_credentials(tmp_path: Path) -> None:
    cfg = _worker_config(tmp_path, free_port())
    base = [sys.executable, "-m", "realtime_worker", "serve", "--config", str(cfg)]
    run = subprocess.run(base, cwd=REPO, capture_output=True, text=True, timeout=60,
                         env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert run.returncode == 2, run.stderr
    assert "no zenoh credentials" in run.stderr and "--zenoh-insecure-loopback" in run.stderr
    off = subprocess.run([*base, "--zenoh-insecure-loopback", "--zenoh-listen",
                          "tcp/0.0.0.0:17999"], cwd=REPO, capture_output=True, text=True,
                         timeout=60, env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert off.returncode == 2, off.stderr
    assert "loopback only" in off.stderr or "off loopback" in off.stderr, off.stderr
