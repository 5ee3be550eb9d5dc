"""The documented site topology on real network links: network namespaces as hosts on two LANs
(tests/security/netns.py; made by the test, removed at its end):

    bench host 10.77.1.2 ── LAN bench ── 10.77.1.1 router 10.77.2.1 ── LAN site ── 10.77.2.2 backend

The site router is a zenoh session in router mode listening on ``tls/`` (mutual TLS + usrpwd,
access control); the real worker and the real backend (``python -m backend``) are its clients
over TLS with their own identities. The backend sees the bench alive and reads its parameters
over zenoh; an unauthenticated zenoh peer on the bench host (multicast scouting on, trying TCP
and TLS to the router) gets nothing. Needs root (``ip netns``); skipped otherwise.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from realtime_worker.io import zenoh_auth
from tests.helpers import wait_for
from tests.security.netns import Network, available
from tests.security.zauth_stack import WORKER, make_identities

REPO = Path(__file__).resolve().parents[2]
pytestmark = [
    pytest.mark.timeout(240),
    pytest.mark.skipif(available() is not None, reason=str(available())),
]
ROUTER_BENCH, BENCH_IP = "10.77.1.1", "10.77.1.2"
ROUTER_BACKEND, BACKEND_IP = "10.77.2.1", "10.77.2.2"
PORT = 7447
ROUTER = f"""
import sys, time
from pathlib import Path
import zenoh
from realtime_worker.io import zenoh_auth
from realtime_worker.io.zenoh_config import ZenohSettings, build_config
s = zenoh.open(build_config(ZenohSettings(
    mode="router", listen=("tls/{ROUTER_BENCH}:{PORT}", "tls/{ROUTER_BACKEND}:{PORT}"),
    **zenoh_auth.identity_settings(Path(sys.argv[1])))))
print("READY", flush=True)
time.sleep(200)
"""
INTRUDER = f"""
import json, os, time, zenoh
cfg = zenoh.Config()
for k, v in {{"mode": "peer", "scouting/multicast/enabled": True,
              "listen/endpoints": ["tcp/{BENCH_IP}:7450"],
              "connect/endpoints": ["tcp/{ROUTER_BENCH}:{PORT}", "tls/{ROUTER_BENCH}:{PORT}"],
              "connect/exit_on_failure": False, "connect/timeout_ms": 2000}}.items():
    cfg.insert_json5(k, json.dumps(v))
s = zenoh.open(cfg)
got = []
sub = s.declare_subscriber("hevbench/**", lambda x: got.append(str(x.key_expr)))
replies = [r for r in s.get("hevbench/virtual/rpc/abort", payload=b"{{}}", timeout=2.0)]
alive = [r for r in s.liveliness().get("hevbench/*/alive/*", timeout=2.0)]
time.sleep(3.0)
print(json.dumps({{"samples": len(got), "replies": len(replies), "alive": len(alive),
                  "routers": len(list(s.info.routers_zid())),
                  "peers": len(list(s.info.peers_zid()))}}), flush=True)
os._exit(0)  # the refused connects are still being retried: do not wait for them
"""


@pytest.fixture
def net() -> Iterator[Network]:
    with Network("hz") as n:
        n.lan("bench", "10.77.1.0/24")
        n.lan("site", "10.77.2.0/24")
        n.plug("router", "bench", ROUTER_BENCH)
        n.plug("bench", "bench", BENCH_IP)
        n.plug("router", "site", ROUTER_BACKEND)
        n.plug("backend", "site", BACKEND_IP)
        yield n


def _in(*cmd: str) -> list[str]:
    return ["timeout", "200", *cmd]  # every process stops by itself


def test_site_over_tls_in_network_namespaces(net: Network, tmp_path: Path) -> None:
    creds = make_identities(tmp_path / "creds", router=True)
    zenoh_auth.make_certificates(creds, "router", [ROUTER_BENCH, ROUTER_BACKEND])
    zenoh_auth.make_certificates(creds, "backend", [BACKEND_IP])
    zenoh_auth.make_certificates(creds, WORKER, [BENCH_IP])
    env = {"PATH": "/usr/sbin:/usr/bin:/bin", "PYTHONPATH": str(REPO), "HOME": str(tmp_path)}
    procs: list[subprocess.Popen[bytes]] = []

    def start(host: str, cmd: list[str], extra: dict[str, str] | None = None) -> None:
        with open(tmp_path / f"{host}.log", "wb") as log:
            procs.append(net.popen(host, _in(*cmd), cwd=REPO, env={**env, **(extra or {})},
                                   stdout=log, stderr=subprocess.STDOUT))

    def health() -> dict[str, object]:
        r = net.run("backend", [sys.executable, "-c",
                                "import urllib.request; print(urllib.request.urlopen("
                                "'http://127.0.0.1:8000/api/health', timeout=3).read().decode())"],
                    timeout=30)
        return json.loads(r.stdout) if r.returncode == 0 else {}

    start("router", [sys.executable, "-c", ROUTER, str(creds / "router")])
    wait_for(lambda: "READY" in (tmp_path / "router.log").read_text(), 30.0, "router")
    start("backend", [sys.executable, "-m", "backend"], {
        "HEVBENCH_DATA_DIR": str(tmp_path / "backend-data"),
        "HEVBENCH_DATABASE_PATH": str(tmp_path / "backend-data" / "db.sqlite3"),
        "HEVBENCH_RERUN_ENABLED": "false", "HEVBENCH_ZENOH_MODE": "client",
        "HEVBENCH_ZENOH_CONNECT": json.dumps([f"tls/{ROUTER_BACKEND}:{PORT}"]),
        "HEVBENCH_ZENOH_IDENTITY": str(creds / "backend")})
    cfg = yaml.safe_load((REPO / "configs/benches/virtual.yaml").read_text())
    cfg["loop"]["realtime"] = {"cpu_affinity": None, "sched_fifo": False,
                               "lock_memory": False}
    cfg["zenoh"] = {"mode": "client", "connect": [f"tls/{ROUTER_BENCH}:{PORT}"],
                    "identity": str(creds / WORKER)}
    (tmp_path / "bench.yaml").write_text(yaml.safe_dump(cfg))
    start("bench", [sys.executable, "-m", "realtime_worker", "serve", "--config",
                    str(tmp_path / "bench.yaml"), "--data-dir", str(tmp_path / "worker-data"),
                    "--max-s", "150", "--log-level", "WARNING"])

    def bench_alive() -> bool:
        for p, host in zip(procs, ("router", "backend", "bench"), strict=True):
            assert p.poll() is None, (tmp_path / f"{host}.log").read_text()
        return health().get("benches_alive") == 1

    wait_for(bench_alive, 90.0, "the backend sees the bench through the TLS router",
             poll_s=1.0)
    r = net.run("bench", [sys.executable, "-c", INTRUDER], timeout=60, cwd=REPO, env=env)
    assert r.returncode == 0, r.stderr
    seen = json.loads(r.stdout.strip().splitlines()[-1])
    assert seen == {"samples": 0, "replies": 0, "alive": 0, "routers": 0, "peers": 0}, seen
    assert health().get("benches_alive") == 1
