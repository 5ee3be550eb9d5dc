"""docker-compose.yml started for real, without Docker: each service's own command, environment
and healthcheck run as plain processes on this machine (Docker cannot pull images here).

The file is parsed with yaml; service host names (``zenoh``, ``backend``) and ``0.0.0.0``
become 127.0.0.1, each published port a free loopback port, each mount target the folder of
its volume (named volume + subpath) or bind source, ``python`` this interpreter. The router
service (the eclipse/zenoh image) is a zenoh session in router mode from Python loading
docker/zenoh/router.json5, the file the image loads. The worker's bench YAML is used as a copy
with only its real-time scheduling off and its own virtual CAN channel (a shared 2-core machine).
Every zenoh link is mutual TLS as in the file (``tls/zenoh:7447`` becomes ``tls/127.0.0.1:<port>``,
which the router's certificate from the ``credentials`` service names, as it does ``zenoh``:
tests/security/test_deploy_site.py keeps the service names).
Then the backend's and the worker's healthchecks must pass: the backend sees the bench alive
through the authenticated router; a zenoh client without a certificate, or with one but
without a password, is refused by the router; the router's access control is the one
`credentials acl` generates for the compose identities.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml
import zenoh

from realtime_worker.io import zenoh_auth
from tests.helpers import free_port, wait_for
from tests.security.zauth_stack import raw_config

REPO = Path(__file__).resolve().parents[2]
COMPOSE = REPO / "docker-compose.yml"
ROUTER_CONFIG = REPO / "docker" / "zenoh" / "router.json5"
HOSTS = ("zenoh", "backend", "0.0.0.0", "127.0.0.1")

pytestmark = pytest.mark.timeout(180)


class Site:
    """The compose file's services mapped onto this machine (module doc)."""

    def __init__(self, tmp: Path, loopback: bool = True) -> None:
        """``loopback=False``: the services run on hosts of their own (network namespaces
        that resolve the service names), so host names and ports stay as written."""
        self.spec = yaml.safe_load(COMPOSE.read_text())
        self.tmp = tmp
        self.loopback = loopback
        self.ports = {p: free_port() for p in (7447, 8000, 9090, 9876)} if loopback else {}

    def mounts(self, service: str) -> list[tuple[str, Path]]:
        out = []
        for v in self.spec["services"][service].get("volumes", []):
            if isinstance(v, str):
                src, target = v.split(":")[:2]
                sub = ""
            else:
                src, target = v["source"], v["target"]
                sub = (v.get("volume") or {}).get("subpath", "")
            local = REPO / src if src.startswith("./") else self.tmp / "volumes" / src / sub
            local.mkdir(parents=True, exist_ok=True) if not src.startswith("./") else None
            out.append((target, local))
        return sorted(out, key=lambda m: -len(m[0]))  # longest target first

    def subst(self, service: str, text: str) -> str:
        for target, local in self.mounts(service):
            text = re.sub(rf"(?<![\w/]){re.escape(target)}(?=/|\b|$)", str(local), text)
        text = re.sub(r"\bpython(?= -m | -c )", sys.executable, text)
        if not self.loopback:
            return text
        hosts = "|".join(re.escape(h) for h in HOSTS)
        text = re.sub(rf"\b({hosts}):(\d+)\b",
                      lambda m: f"127.0.0.1:{self.ports.get(int(m[2]), int(m[2]))}", text)
        return "127.0.0.1" if text == "0.0.0.0" else text

    def env(self, service: str) -> dict[str, str]:
        env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(REPO), "HOME": str(self.tmp)}
        for k, v in (self.spec["services"][service].get("environment") or {}).items():
            v = str(v)
            env[k] = str(self.ports[int(v)]) if v.isdigit() and int(v) in self.ports \
                else self.subst(service, v)
        return env

    def command(self, service: str, key: str = "command") -> list[str]:
        s = self.spec["services"][service]
        cmd = s[key] if key == "command" else s["healthcheck"]["test"][1:]
        cmd = shlex.split(cmd) if isinstance(cmd, str) else [str(c) for c in cmd]
        return [sys.executable if c == "python" else self.subst(service, c) for c in cmd]


def _bench_copy(tmp: Path) -> Path:
    cfg = yaml.safe_load((REPO / "configs/benches/virtual.yaml").read_text())
    cfg["loop"]["realtime"] = {"cpu_affinity": None, "sched_fifo": False, "lock_memory": False}
    cfg["link"]["channel"] = f"compose-{os.getpid()}-{tmp.name}"
    path = tmp / "virtual.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


@pytest.fixture
def site(tmp_path: Path) -> Iterator[tuple[Site, list[subprocess.Popen[bytes]]]]:
    procs: list[subprocess.Popen[bytes]] = []
    yield Site(tmp_path), procs
    for p in reversed(procs):
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=5)


def _start(site: Site, service: str, cmd: list[str], procs: list[subprocess.Popen[bytes]],
           log: Path) -> None:
    with open(log, "wb") as f:  # every process stops by itself: `timeout` bounds it
        procs.append(subprocess.Popen(["timeout", "170", *cmd], cwd=REPO, env=site.env(service),
                                      stdout=f, stderr=subprocess.STDOUT,
                                      start_new_session=True))


def test_compose_services_start_and_the_backend_sees_the_bench(
        site: tuple[Site, list[subprocess.Popen[bytes]]], tmp_path: Path) -> None:
    s, procs = site
    # 1. the one-shot credentials service (run twice: the second keeps the passwords)
    for again in (False, True):
        r = subprocess.run(s.command("credentials"), cwd=REPO, env=s.env("credentials"),
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        assert r.stdout.count("kept (current)") == (3 if again else 0), r.stdout
    creds = s.tmp / "volumes" / "zenoh-credentials"
    assert sorted(zenoh_auth.identities(creds)) == ["backend", "router", "worker-virtual"]
    assert all(oct(p.stat().st_mode & 0o777) == "0o600" for p in creds.glob("*/*"))
    for name in zenoh_auth.identities(creds):  # its certificate beside its password
        assert {p.name for p in (creds / name).iterdir()} == {
            "usrpwd", "dictionary", "ca.pem", "cert.pem", "key.pem"}, name

    # 2. the router: router.json5 as the image loads it, mounts and ports mapped
    text = s.subst("zenoh", ROUTER_CONFIG.read_text())
    router = zenoh.open(zenoh.Config.from_json5(text))
    try:
        generated = zenoh.Config()  # both read back through zenoh (same defaults filled in)
        generated.insert_json5("access_control", json.dumps(
            zenoh_auth.access_control(zenoh_auth.identities(creds))))
        assert zenoh.Config.from_json5(text).get_json("access_control") == \
            generated.get_json("access_control"), \
            "router.json5 access_control differs from `credentials acl`: paste it again"
        port = s.ports[7447]
        backend_id = creds / "backend"
        user, password = zenoh_auth.read_credentials(backend_id / zenoh_auth.USRPWD_FILE)
        ca = {"root_ca_certificate": str(creds / "ca" / "ca.pem")}
        cert = {**ca, "enable_mtls": True,
                "connect_certificate": str(backend_id / zenoh_auth.CERT_FILE),
                "connect_private_key": str(backend_id / zenoh_auth.KEY_FILE)}
        for ep, usrpwd, tls in ((f"tcp/127.0.0.1:{port}", (user, password), {}),  # plain TCP
                                (f"tls/127.0.0.1:{port}", (user, password), ca),  # no cert
                                (f"tls/127.0.0.1:{port}", (None, None), cert)):  # no password
            with pytest.raises(zenoh.ZError):
                zenoh.open(raw_config(ep, *usrpwd, **tls))
        zenoh.open(raw_config(f"tls/127.0.0.1:{port}", user, password, **cert)).close()

        # 3. backend and worker, their commands and environments
        _start(s, "backend", s.command("backend"), procs, tmp_path / "backend.log")
        backend_ok = s.command("backend", "healthcheck")
        wait_for(lambda: subprocess.run(backend_ok, env=s.env("backend"), cwd=REPO,
                                        capture_output=True).returncode == 0
                 or procs[0].poll() is not None, 60.0, "backend healthcheck", poll_s=0.5)
        assert procs[0].poll() is None, (tmp_path / "backend.log").read_text()
        worker = s.command("worker-virtual")
        worker[worker.index("configs/benches/virtual.yaml")] = str(_bench_copy(tmp_path))
        _start(s, "worker-virtual", worker, procs, tmp_path / "worker.log")
        worker_ok = s.command("worker-virtual", "healthcheck")

        def healthy() -> bool:
            assert procs[1].poll() is None, (tmp_path / "worker.log").read_text()
            return subprocess.run(worker_ok, env=s.env("worker-virtual"), cwd=REPO,
                                  capture_output=True).returncode == 0

        wait_for(healthy, 60.0, "worker healthcheck: the backend sees the bench alive",
                 poll_s=0.5)
        # each has its own data volume: the worker's runs are not on the backend's disk
        assert s.mounts("backend")[-1][1] != s.mounts("worker-virtual")[-1][1]
    finally:
        router.close()
