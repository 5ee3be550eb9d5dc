"""The namespace harness the deployment tests stand on: hosts reach each other only over the
LANs they are plugged into, and nothing is left behind."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.security.netns import Network, available

pytestmark = [pytest.mark.timeout(60),
              pytest.mark.skipif(available() is not None, reason=str(available()))]

SERVE = ("import socket; s = socket.create_server(('{ip}', 5000)); print('up', flush=True);"
         " c, _ = s.accept(); c.sendall(b'hello'); c.close()")
DIAL = ("import socket, sys; c = socket.create_connection(('{ip}', 5000), timeout=2);"
        " sys.stdout.write(c.recv(5).decode())")


def _namespaces() -> str:
    return subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout


def test_hosts_talk_over_their_lan_only() -> None:
    with Network("hbh") as net:
        net.lan("a", "10.77.9.0/24")
        net.lan("b", "10.77.10.0/24")
        net.plug("server", "a", "10.77.9.1")
        net.plug("client", "a", "10.77.9.2")
        net.plug("stranger", "b", "10.77.10.2")
        server = net.popen("server", [sys.executable, "-c", SERVE.format(ip="10.77.9.1")],
                           stdout=subprocess.PIPE, text=True)
        assert server.stdout is not None and server.stdout.readline().strip() == "up"
        far = net.run("stranger", [sys.executable, "-c", DIAL.format(ip="10.77.9.1")])
        assert far.returncode != 0 and "unreachable" in far.stderr.lower(), far.stderr
        near = net.run("client", [sys.executable, "-c", DIAL.format(ip="10.77.9.1")])
        assert near.stdout == "hello", near.stderr
        prefix = net.prefix
        assert prefix in _namespaces()
    assert prefix not in _namespaces()


def test_addresses_outside_the_test_range_are_refused() -> None:
    with Network("hbh") as net, pytest.raises(ValueError, match="outside"):
        net.lan("x", "192.168.1.0/24")


def test_host_names_resolve_inside_the_host_only() -> None:
    with Network("hbh") as net:
        net.lan("a", "10.77.9.0/24")
        net.plug("client", "a", "10.77.9.2")
        net.names("client", {"router": "10.77.9.1"})
        look = [sys.executable, "-c", "import socket; print(socket.gethostbyname('router'))"]
        assert net.run("client", look).stdout.strip() == "10.77.9.1"
        folder = f"/etc/netns/{net.hosts['client']}"
    assert subprocess.run(look, capture_output=True).returncode != 0
    assert not os.path.exists(folder)
