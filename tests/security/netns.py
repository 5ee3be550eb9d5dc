"""Hosts and LANs made of Linux network namespaces, for deployment tests.

A host is a network namespace with its own loopback; a LAN is a bridge inside a namespace of
its own (so nothing is added to the machine's own network); a veth pair plugs a host into a
LAN with an address the test chooses (10.77.0.0/16 only). Processes run in a host with
``ip netns exec``. Everything is removed on close, processes first.

    with Network("dep") as net:
        net.lan("bench", "10.77.1.0/24")
        net.plug("router", "bench", "10.77.1.1")
        proc = net.popen("router", [sys.executable, "-c", "..."])
"""

from __future__ import annotations

import ipaddress
import os
import shutil
import signal
import subprocess
from collections.abc import Sequence
from pathlib import Path
from typing import Any

ALLOWED = ipaddress.ip_network("10.77.0.0/16")


def available() -> str | None:
    """Why namespaces cannot be made here, or None."""
    if os.geteuid() != 0:
        return "needs root for ip netns"
    if shutil.which("ip") is None:
        return "needs iproute2 (ip)"
    return None


def _ip(*args: str) -> None:
    done = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    if done.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


class Network:
    """Namespaces named ``<tag><pid>-<host>`` so parallel test runs never share one."""

    def __init__(self, tag: str) -> None:
        self.prefix = f"{tag}{os.getpid() % 100000}"
        self.hosts: dict[str, str] = {}
        self.lans: dict[str, tuple[str, ipaddress.IPv4Network]] = {}
        self.procs: list[subprocess.Popen[Any]] = []
        self._veths = 0
        self._files: list[Path] = []
        self._sigterm: Any = None

    def __enter__(self) -> Network:
        # a SIGTERM to the test (a CI job cancelled) unwinds through close() as well
        self._sigterm = signal.signal(signal.SIGTERM, _interrupt)
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _ns(self, name: str) -> str:
        return f"{self.prefix}-{name}"

    def host(self, name: str) -> str:
        if name not in self.hosts:
            ns = self._ns(name)
            _ip("netns", "add", ns)
            self.hosts[name] = ns
            _ip("-n", ns, "link", "set", "lo", "up")
        return self.hosts[name]

    def lan(self, name: str, subnet: str) -> None:
        net = ipaddress.ip_network(subnet)
        if not net.subnet_of(ALLOWED):  # type: ignore[arg-type]
            raise ValueError(f"LAN {subnet} outside {ALLOWED}")
        ns = self.host(f"lan-{name}")
        _ip("-n", ns, "link", "add", "br0", "type", "bridge")
        _ip("-n", ns, "link", "set", "br0", "up")
        self.lans[name] = (ns, net)  # type: ignore[assignment]

    def plug(self, host: str, lan: str, address: str) -> None:
        """Connect ``host`` to ``lan`` with ``address`` (inside the LAN's subnet)."""
        lan_ns, net = self.lans[lan]
        if ipaddress.ip_address(address) not in net:
            raise ValueError(f"{address} is not in LAN {lan} ({net})")
        ns = self.host(host)
        self._veths += 1
        inner, outer = f"{self.prefix[:8]}v{self._veths}a", f"{self.prefix[:8]}v{self._veths}b"
        _ip("link", "add", inner, "type", "veth", "peer", "name", outer)
        _ip("link", "set", inner, "netns", ns)
        _ip("link", "set", outer, "netns", lan_ns)
        _ip("-n", lan_ns, "link", "set", outer, "master", "br0")
        _ip("-n", lan_ns, "link", "set", outer, "up")
        _ip("-n", ns, "addr", "add", f"{address}/{net.prefixlen}", "dev", inner)
        _ip("-n", ns, "link", "set", inner, "up")

    def names(self, host: str, names: dict[str, str]) -> None:
        """Host names ``host`` resolves (name -> address), as a site's DNS or Docker's would:
        ``ip netns exec`` shows ``/etc/netns/<namespace>/hosts`` as its ``/etc/hosts``."""
        folder = Path("/etc/netns") / self.host(host)
        folder.mkdir(parents=True, exist_ok=True)
        self._files.append(folder)
        lines = ["127.0.0.1 localhost", *(f"{a} {n}" for n, a in names.items())]
        (folder / "hosts").write_text("\n".join(lines) + "\n")

    def popen(self, host: str, argv: Sequence[str], **kwargs: Any) -> subprocess.Popen[Any]:
        """Start ``argv`` inside ``host``; it is killed (its process group) at close."""
        proc = subprocess.Popen(["ip", "netns", "exec", self.hosts[host], *argv],
                                start_new_session=True, **kwargs)
        self.procs.append(proc)
        return proc

    def run(self, host: str, argv: Sequence[str], timeout: float = 60,
            **kwargs: Any) -> subprocess.CompletedProcess[str]:
        return subprocess.run(["ip", "netns", "exec", self.hosts[host], *argv],
                              capture_output=True, text=True, timeout=timeout, **kwargs)

    def stop(self, proc: subprocess.Popen[Any], timeout: float = 10) -> int | None:
        """SIGTERM the process group, SIGKILL after ``timeout``; the exit code."""
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGTERM)
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5)
            except ProcessLookupError:
                pass
        return proc.returncode

    def close(self) -> None:
        for proc in self.procs:
            self.stop(proc)
        for ns in self.hosts.values():
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)
        for folder in self._files:
            shutil.rmtree(folder, ignore_errors=True)
        self._files.clear()
        self.hosts.clear()
        self.lans.clear()
        if self._sigterm is not None:
            signal.signal(signal.SIGTERM, self._sigterm)
            self._sigterm = None
