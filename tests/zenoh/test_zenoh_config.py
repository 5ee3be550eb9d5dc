"""zenoh_config: the policy (multicast off, explicit listen) and the worker's run-alone fallback."""

from __future__ import annotations

import json
from pathlib import Path

import pydantic
import pytest
import zenoh

from realtime_worker import contract as c
from realtime_worker.io.zenoh_config import ZenohSettings, build_config

from .conftest import backend_settings, free_port, wait_until, worker_settings

BOOT = "0123456789abcdef"


def test_defaults() -> None:
    w = ZenohSettings.worker_default()
    assert w.mode == "peer"
    assert w.connect == ("tcp/127.0.0.1:7447",) and w.listen == ("tcp/127.0.0.1:7448",)
    assert ZenohSettings.backend_default().listen == ("tcp/127.0.0.1:7447",)
    cfg = build_config(w)
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("scouting/gossip/enabled")) is False
    assert json.loads(cfg.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7448"]
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(cfg.get_json("connect/exit_on_failure")) is False


@pytest.mark.parametrize(("changes", "message"), [
    ({"listen": []}, "needs explicit listen endpoints"),
    ({"listen": ["tcp/0.0.0.0:7448"]}, "'tcp/0.0.0.0:7448' is off loopback.*must be tls/"),
    ({"listen": ["tcp/[::]:7448"]}, r"'tcp/\[::\]:7448' is off loopback"),
    ({"listen": ["udp/127.0.0.1:7448"]}, "must look like tcp/"),
    ({"listen": ["tcp/10.1.2.3:7448"]}, "listen endpoint 'tcp/10.1.2.3:7448' is off loopback"),
    ({"connect": ["tcp/10.1.2.3:7447"]}, "connect endpoint 'tcp/10.1.2.3:7447' is off loopb"),
    ({"connect": ["tcp/zenoh:7447"]}, "use 'tls/zenoh:7447'.*credentials certs"),
    ({"listen": ["tls/127.0.0.1:7448"]}, "need the tls settings"),
    ({"overrides": {"transport/auth/usrpwd/user": "x"}}, "typed setting"),
    ({"overrides": {"transport": {"auth": {}}}}, "typed setting"),
    ({"connect": ["tcp/127.0.0.1:0"]}, "port 0 cannot be connected"),
    ({"connect": ["tcp/127.0.0.1:99999"]}, "out of range"),
    ({"mode": "gateway"}, "mode"),
    ({"mode": "client"}, "client does not listen"),
    ({"overrides": {"scouting/multicast/enabled": True}}, "typed setting"),
    ({"overrides": {"listen/endpoints": ["tcp/0.0.0.0:1"]}}, "typed setting"),
    ({"overrides": {"transport/x": object()}}, "not JSON"),
    ({"lease": 5}, "Extra inputs are not permitted"),
])
def test_policy_rejections(changes: dict, message: str) -> None:  # type: ignore[type-arg]
    with pytest.raises(pydantic.ValidationError, match=message):
        ZenohSettings.worker_default(**changes)


def test_client_mode_and_overrides() -> None:
    s = ZenohSettings(mode="client", connect=("tcp/127.0.0.1:7447",),
                      overrides={"transport/link/tx/queue/size/data": 4})
    cfg = build_config(s)
    assert json.loads(cfg.get_json("mode")) == "client"
    assert json.loads(cfg.get_json("transport/link/tx/queue/size/data")) == 4
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False


def test_yaml_file_holds_only_overrides(tmp_path: Path) -> None:
    f = tmp_path / "zenoh.yaml"
    f.write_text("connect: [tcp/127.0.0.1:9000]\nlease_ms: 5000\n")
    s = ZenohSettings.from_yaml(f, ZenohSettings.worker_default())
    assert s.connect == ("tcp/127.0.0.1:9000",) and s.lease_ms == 5000
    assert s.listen == ("tcp/127.0.0.1:7448",)  # untouched default
    f.write_text("multicast: true\n")
    with pytest.raises(pydantic.ValidationError, match="multicast"):
        ZenohSettings.from_yaml(f, ZenohSettings.worker_default())


def test_busy_listen_port_fails_loudly() -> None:
    port = free_port()
    first = zenoh.open(build_config(backend_settings(port)))
    try:
        with pytest.raises(zenoh.ZError, match="Address already in use"):
            zenoh.open(build_config(backend_settings(port)))
    finally:
        first.close()


def test_worker_runs_alone_then_joins_a_late_backend() -> None:
    """Nothing on the connect port: the worker still opens, tools reach it on its own listen
    port, and a backend started later on the connect port is joined by the connect retry."""
    backend_port, worker_port = free_port(), free_port()
    worker = zenoh.open(build_config(worker_settings(backend_port, worker_port)))
    token = worker.liveliness().declare_token(c.alive_key("alone", BOOT))
    seen_by_tool: list[str] = []
    seen_by_backend: list[str] = []
    tool = zenoh.open(build_config(ZenohSettings(
        connect=(f"tcp/127.0.0.1:{worker_port}",), listen=(f"tcp/127.0.0.1:{free_port()}",))))
    backend = None
    try:
        sub1 = tool.liveliness().declare_subscriber(
            c.wildcard(c.Topic.ALIVE), lambda s: seen_by_tool.append(str(s.key_expr)),
            history=True)
        wait_until(lambda: seen_by_tool == [f"hevbench/alone/alive/{BOOT}"], 5, "tool sees worker")
        backend = zenoh.open(build_config(backend_settings(backend_port)))
        sub2 = backend.liveliness().declare_subscriber(
            c.wildcard(c.Topic.ALIVE), lambda s: seen_by_backend.append(str(s.key_expr)),
            history=True)
        wait_until(lambda: f"hevbench/alone/alive/{BOOT}" in seen_by_backend, 5, "backend joined")
        sub1.undeclare()
        sub2.undeclare()
    finally:
        token.undeclare()
        tool.close()
        worker.close()
        if backend is not None:
            backend.close()


def test_bench_file_endpoints_reads_the_zenoh_section_alone(tmp_path: Path) -> None:
    from realtime_worker.io.zenoh_config import ZenohEndpoints, bench_file_endpoints
    from realtime_worker.runtime.bench_config import load_bench_config

    root = Path(__file__).resolve().parents[2]
    for bench in sorted((root / "configs" / "benches").glob("*.yaml")):
        assert bench_file_endpoints(bench) == load_bench_config(bench).zenoh  # same section
    bare = tmp_path / "bare.yaml"
    bare.write_text("bench: bare\n")
    assert bench_file_endpoints(bare) == ZenohEndpoints()
    assert ZenohEndpoints().settings() == ZenohSettings.worker_default()
    bad = tmp_path / "bad.yaml"
    for text, problem in (("bench: [", "not valid YAML"),
                          ("zenoh: 3\n", "expected a mapping for zenoh"),
                          ("zenoh: {lsiten: []}\n", "lsiten")):
        bad.write_text(text)
        with pytest.raises(ValueError, match=problem):
            bench_file_endpoints(bad)
    bad.write_text("zenoh: {listen: ['tcp/0.0.0.0:7448']}\n")  # checked as zenoh settings
    with pytest.raises(ValueError, match="'tcp/0.0.0.0:7448' is off loopback"):
        bench_file_endpoints(bad)


def test_launcher_worker_ports_come_from_the_bench_file(tmp_path: Path) -> None:
    from backend.launcher import worker_ports

    cfg = tmp_path / "b.yaml"
    cfg.write_text("bench: b\nzenoh:\n  listen: ['tcp/127.0.0.1:7460']\n")
    assert worker_ports(["python", "-m", "realtime_worker", "serve", "--config", str(cfg)]) == [
        ("127.0.0.1", 7460, "worker zenoh")]
    cfg.write_text("bench: [")  # the worker reports a bad file itself, with its own message
    assert worker_ports(["serve", "--config", str(cfg)]) == []
    assert worker_ports(["serve", "--config", str(tmp_path / "missing.yaml")]) == []
    assert worker_ports(["serve", "--zenoh-listen", "tcp/127.0.0.1:7461"]) == [
        ("127.0.0.1", 7461, "worker zenoh")]
