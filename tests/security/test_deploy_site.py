"""docker-compose.yml deployed as a site on real network links: network namespaces as hosts
(tests/security/netns.py; made by the test, removed at its end, processes first):

    LAN bench 10.77.1.0/24: site router .1, bench PC .2 (worker), backend .3, rogue peer .9
    LAN office 10.77.2.0/24: backend .3 (second link), remote viewer host .4

Each host resolves the compose service names (``zenoh``, ``backend``) to their addresses, so
the compose file's own commands, environment and healthchecks run as written
(tests/compose/test_compose_starts.py maps mounts and ``python``): zenoh over ``tls/zenoh:7447``
(mutual TLS + usrpwd) with the certificates the ``credentials`` service makes, the router's
checked against the name ``zenoh``. On top, what docs/deployment.md says for the console
facing other machines: the backend serving HTTPS itself (``HEVBENCH_TLS_CERT``/
``HEVBENCH_TLS_KEY``, its certificate made again for the addresses browsers use). The site
router is a zenoh session in router mode loading docker/zenoh/router.json5.

The remote viewer host reaches only the backend's HTTPS port; its Chromium logs in with the
first-login link, starts a run and sees live SOC and torque and the relayed Rerun stream, with
every request to another origin blocked. A zenoh peer without credentials on the bench LAN
gets no sample and no reply from the router's port (over tcp or tls) nor the worker's address.
Needs root (``ip netns``); skipped otherwise.
"""

from __future__ import annotations

import base64
import hashlib
import json
import re
import ssl
import subprocess
import sys
import time
from pathlib import Path

import pytest

from realtime_worker.io import zenoh_auth
from tests.compose.test_compose_starts import ROUTER_CONFIG, Site, _bench_copy
from tests.helpers import wait_for
from tests.security.netns import Network, available

REPO = Path(__file__).resolve().parents[2]
SHOTS = REPO / "test-artifacts" / "security"
pytestmark = [pytest.mark.timeout(600), pytest.mark.browser,
              pytest.mark.skipif(available() is not None, reason=str(available()))]
ROUTER, BENCH_PC, BACKEND, ROGUE = "10.77.1.1", "10.77.1.2", "10.77.1.3", "10.77.1.9"
BACKEND_OFFICE, VIEWER = "10.77.2.3", "10.77.2.4"
NAMES = {"zenoh": ROUTER, "backend": BACKEND}
ROUTER_SCRIPT = """
import sys, time, zenoh
s = zenoh.open(zenoh.Config.from_json5(open(sys.argv[1]).read()))
print("READY", flush=True)
time.sleep(600)
"""
ROGUE_SCRIPT = f"""
import json, os, time, zenoh
got, replies, alive = [], 0, 0
for ep in ["tcp/{ROUTER}:7447", "tls/{ROUTER}:7447", "tcp/{BENCH_PC}:7448"]:
    cfg = zenoh.Config()
    for k, v in {{"mode": "peer", "scouting/multicast/enabled": False,
                  "listen/endpoints": [], "connect/endpoints": [ep],
                  "connect/exit_on_failure": False, "connect/timeout_ms": 2000}}.items():
        cfg.insert_json5(k, json.dumps(v))
    s = zenoh.open(cfg)
    s.declare_subscriber("hevbench/**", lambda x: got.append(str(x.key_expr)))
    replies += len(list(s.get("hevbench/**", payload=b"{{}}", timeout=2.0)))
    alive += len(list(s.liveliness().get("hevbench/**", timeout=2.0)))
time.sleep(2.0)
print(json.dumps({{"samples": len(got), "replies": replies, "alive": alive}}), flush=True)
os._exit(0)  # the refused connects are still being retried: do not wait for them
"""


def _to_https(site: Site) -> None:
    """docs/deployment.md for the console off the machine: the backend on HTTPS with its
    identity's certificate (the healthchecks then ask over https)."""
    svc = site.spec["services"]
    for name in ("backend", "worker-virtual"):
        svc[name] = json.loads(json.dumps(svc[name]).replace("http://", "https://"))
    svc["backend"]["environment"].update(HEVBENCH_TLS_CERT="/app/zenoh/cert.pem",
                                         HEVBENCH_TLS_KEY="/app/zenoh/key.pem")


def _spki(cert: Path) -> str:
    """base64 sha256 of the certificate's public key (Chromium's pin format)."""
    pub = subprocess.run(["openssl", "x509", "-in", str(cert), "-noout", "-pubkey"],
                         capture_output=True, check=True).stdout
    der = subprocess.run(["openssl", "pkey", "-pubin", "-outform", "der"], input=pub,
                         capture_output=True, check=True).stdout
    return base64.b64encode(hashlib.sha256(der).digest()).decode()


def _topology(net: Network) -> None:
    net.lan("bench", "10.77.1.0/24")
    net.lan("office", "10.77.2.0/24")
    for host, lan, ip in (("router", "bench", ROUTER), ("bench", "bench", BENCH_PC),
                          ("backend", "bench", BACKEND), ("rogue", "bench", ROGUE),
                          ("backend", "office", BACKEND_OFFICE), ("viewer", "office", VIEWER)):
        net.plug(host, lan, ip)
    for host in ("router", "bench", "backend", "rogue", "viewer"):
        net.names(host, NAMES)


def _reachable(net: Network, host: str, ip: str, port: int) -> bool:
    probe = ("import socket, sys; socket.create_connection((sys.argv[1], int(sys.argv[2])), "
             "timeout=2)")
    return net.run(host, [sys.executable, "-c", probe, ip, str(port)], timeout=20).returncode == 0


def test_compose_site_in_namespaces_over_tls(tmp_path: Path) -> None:
    site = Site(tmp_path, loopback=False)
    assert "tls/zenoh:7447" in json.dumps(site.spec["services"]["worker-virtual"])  # as shipped
    _to_https(site)
    creds = tmp_path / "volumes" / "zenoh-credentials"
    logs: dict[str, Path] = {}
    t0 = time.monotonic()

    def phase(what: str) -> None:  # shown with a failure: where the time went
        print(f"{time.monotonic() - t0:6.1f} s  {what}", flush=True)

    with Network("dep") as net:
        _topology(net)

        def start(host: str, service: str, cmd: list[str]) -> subprocess.Popen[bytes]:
            logs[host] = tmp_path / f"{host}.log"
            with open(logs[host], "wb") as log:
                return net.popen(host, ["timeout", "590", *cmd], cwd=REPO,
                                 env=site.env(service), stdout=log, stderr=subprocess.STDOUT)

        def check(host: str, service: str) -> bool:
            env = {**site.env(service), "SSL_CERT_FILE": str(creds / "ca" / "ca.pem")}
            return net.run(host, site.command(service, "healthcheck"), env=env, cwd=REPO,
                           timeout=30).returncode == 0

        def alive(*procs: subprocess.Popen[bytes]) -> None:
            for p, host in zip(procs, logs, strict=False):
                assert p.poll() is None, f"{host}: {logs[host].read_text()[-3000:]}"

        # credentials and certificates (the compose one-shot), then the backend's again for
        # the addresses browsers use (HTTPS; `credentials certs`)
        r = net.run("backend", site.command("credentials"), env=site.env("credentials"),
                    cwd=REPO)
        assert r.returncode == 0, r.stderr
        phase("credentials")
        zenoh_auth.make_certificates(creds, "backend",
                                     ["backend", BACKEND, BACKEND_OFFICE, "127.0.0.1"])
        phase("certificates")

        config = tmp_path / "router.json5"
        config.write_text(site.subst("zenoh", ROUTER_CONFIG.read_text()))
        router = start("router", "zenoh", [sys.executable, "-c", ROUTER_SCRIPT, str(config)])
        wait_for(lambda: "READY" in logs["router"].read_text() or router.poll() is not None,
                 30.0, "router")
        alive(router)
        phase("router")

        backend = start("backend", "backend", site.command("backend"))
        wait_for(lambda: check("backend", "backend") or backend.poll() is not None, 90.0,
                 "backend healthcheck (HTTPS)", poll_s=1.0)
        alive(router, backend)
        phase("backend healthy")
        worker_cmd = site.command("worker-virtual")
        worker_cmd[worker_cmd.index("configs/benches/virtual.yaml")] = str(_bench_copy(tmp_path))
        worker = start("bench", "worker-virtual", worker_cmd)

        def healthy() -> bool:
            alive(router, backend, worker)
            return check("bench", "worker-virtual")

        wait_for(healthy, 90.0, "worker healthcheck: the backend sees the bench over TLS",
                 poll_s=1.0)
        phase("worker healthy")

        # the viewer host: the backend's HTTPS port, nothing else
        assert _reachable(net, "viewer", BACKEND_OFFICE, 8000)
        for ip, port in ((BACKEND_OFFICE, 9090), (BACKEND_OFFICE, 9876), (ROUTER, 7447),
                         (BENCH_PC, 7448)):
            assert not _reachable(net, "viewer", ip, port), f"viewer reaches {ip}:{port}"
        origin = f"https://{BACKEND_OFFICE}:8000"
        ca = ssl.create_default_context(cafile=str(creds / "ca" / "ca.pem"))
        ca_check = ("import ssl, sys, urllib.request; urllib.request.urlopen(sys.argv[1] + "
                    "'/api/health', timeout=5, context=ssl.create_default_context("
                    "cafile=sys.argv[2]))")
        assert net.run("viewer", [sys.executable, "-c", ca_check, origin,
                                  str(creds / "ca" / "ca.pem")], timeout=30).returncode == 0, \
            "the backend's certificate chain does not check against the CA"
        assert ca.verify_mode == ssl.CERT_REQUIRED
        plain = net.run("viewer", [sys.executable, "-c", "import sys, urllib.request; "
                                   "urllib.request.urlopen(sys.argv[1], timeout=5)",
                                   f"http://{BACKEND_OFFICE}:8000/api/health"], timeout=30)
        assert plain.returncode != 0, "the backend answered plain HTTP"

        # the one-time link the backend printed, on the address the viewer uses
        link = re.search(r"https://\S+/#/login\?token=\S+", logs["backend"].read_text())
        assert link, logs["backend"].read_text()[-3000:]
        login_url = re.sub(r"https://[^/]+", origin, link[0])

        # meanwhile, an unauthenticated peer on the bench LAN (checked below)
        rogue = net.popen("rogue", ["timeout", "120", sys.executable, "-c", ROGUE_SCRIPT],
                          cwd=REPO, env=site.env("worker-virtual"), stdout=subprocess.PIPE,
                          stderr=subprocess.PIPE, text=True)
        SHOTS.mkdir(parents=True, exist_ok=True)
        shot = SHOTS / "deploy-remote-viewer.png"
        r = net.run("viewer", [sys.executable, "-m", "tests.security.deploy_browser",
                               "--origin", origin, "--login-url", login_url, "--bench",
                               "virtual", "--spki", _spki(creds / "backend" / "cert.pem"),
                               "--shot", str(shot)],
                    timeout=330, cwd=REPO, env={**site.env("backend"), "HOME": str(tmp_path)})
        said = "\n".join(ln for ln in r.stderr.splitlines() if ln.startswith("browser: "))
        assert r.returncode == 0, f"{said}\n{r.stderr[-3000:]}"
        phase(f"browser done: {said}")
        seen = json.loads(r.stdout.strip().splitlines()[-1])
        assert seen["blocked"] == [] and seen["error_pages"] == [], seen
        assert seen["relay_bytes"] > 0 and set(seen["relay_status"]) == {200}, seen
        assert seen["cookie_secure"] and all(seen["cookie_secure"]), seen

        # the unauthenticated peer on the bench LAN got nothing
        out, err = rogue.communicate(timeout=120)
        assert rogue.returncode == 0, err[-3000:]
        assert json.loads(out.strip().splitlines()[-1]) == \
            {"samples": 0, "replies": 0, "alive": 0}, out
        phase("rogue done")
        alive(router, backend, worker)
