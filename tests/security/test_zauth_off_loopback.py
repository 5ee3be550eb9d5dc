"""Links that leave the machine are tls/ with mutual TLS, wherever the zenoh settings come
from: a plain tcp/ endpoint off loopback (an interface address, a host name such as a compose
service name, the unspecified address 0.0.0.0) in the backend's ``HEVBENCH_ZENOH_*``
settings, in a bench YAML or on the worker's command line is refused before anything opens,
with a message that names the endpoint and says tls/ and ``credentials certs``; the same
endpoint as tls/ with the identity's certificates is accepted. A real ``python -m backend``
and a real ``python -m realtime_worker serve`` exit 2 with that message."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from backend.app import create_app
from realtime_worker.io import zenoh_auth
from realtime_worker.io.zenoh_config import ZenohSettings
from realtime_worker.runtime.bench_config import BenchConfigError, load_bench_config
from tests.backend.conftest import REPO, free_port, make_settings
from tests.security.zauth_stack import BACKEND, WORKER, make_identities

pytestmark = pytest.mark.timeout(180)  # each process imports the backend or the worker
OFF = ("tcp/10.77.1.1:7447", "tcp/zenoh:7447")


def _refusal(ep: str, kind: str) -> str:
    """What the message says (a regular expression)."""
    return (f"{kind} endpoint '{re.escape(ep)}' is off loopback.*must be tls/ with mutual TLS"
            f".*use '{re.escape('tls/' + ep.removeprefix('tcp/'))}'.*python -m "
            "realtime_worker credentials certs")


@pytest.fixture
def creds(tmp_path: Path) -> Path:
    d = make_identities(tmp_path / "creds")
    for name in (BACKEND, WORKER):
        zenoh_auth.make_certificates(d, name, ["127.0.0.1"])
    return d


def test_backend_settings_refuse_tcp_off_loopback(tmp_path: Path, creds: Path) -> None:
    ident = creds / BACKEND
    for ep in OFF:
        client = make_settings(tmp_path / "c", free_port(), zenoh_mode="client",
                               zenoh_connect=[ep], zenoh_identity=ident)
        with pytest.raises(ValueError, match=_refusal(ep, "connect")):
            create_app(client)
        ok = client.model_copy(update={"zenoh_connect": ["tls/" + ep.removeprefix("tcp/")]})
        assert ZenohSettings.from_backend(ok).tls is not None  # tls/ + its certificates
    everywhere = f"tcp/0.0.0.0:{free_port()}"  # every interface: off loopback
    with pytest.raises(ValueError, match=_refusal(everywhere, "listen")):
        create_app(make_settings(tmp_path / "l", free_port(), zenoh_listen=[everywhere],
                                 zenoh_identity=ident))


def test_python_m_backend_exits_with_the_reason(tmp_path: Path, creds: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO), "HEVBENCH_DATA_DIR": str(tmp_path / "data"),
           "HEVBENCH_DATABASE_PATH": str(tmp_path / "data" / "db.sqlite3"),
           "HEVBENCH_PORT": str(free_port()), "HEVBENCH_RERUN_ENABLED": "false",
           "HEVBENCH_ZENOH_MODE": "client", "HEVBENCH_ZENOH_CONNECT": json.dumps([OFF[1]]),
           "HEVBENCH_ZENOH_IDENTITY": str(creds / BACKEND)}
    r = subprocess.run([sys.executable, "-m", "backend"], env=env, cwd=tmp_path,
                       capture_output=True, text=True, timeout=150)
    assert r.returncode == 2, r.stderr[-3000:]
    assert re.search(_refusal(OFF[1], "connect"), r.stderr), r.stderr[-3000:]


def _bench_yaml(tmp: Path, zenoh: dict[str, object]) -> Path:
    cfg = yaml.safe_load((REPO / "configs/benches/virtual.yaml").read_text())
    cfg["zenoh"] = zenoh
    cfg["data_dir"] = str(tmp / "data")
    path = tmp / f"bench-{len(list(tmp.glob('bench-*')))}.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_bench_yaml_refuses_tcp_off_loopback(tmp_path: Path, creds: Path) -> None:
    ident = str(creds / WORKER)
    for ep in OFF:
        bad = _bench_yaml(tmp_path, {"mode": "client", "connect": [ep], "identity": ident})
        with pytest.raises(BenchConfigError, match=f"{re.escape(str(bad))}: zenoh: .*"
                                                   + _refusal(ep, "connect")):
            load_bench_config(bad)
        good = _bench_yaml(tmp_path, {"mode": "client", "identity": ident,
                                      "connect": ["tls/" + ep.removeprefix("tcp/")]})
        assert load_bench_config(good).zenoh.settings().tls is not None
    listen = _bench_yaml(tmp_path, {"listen": ["tcp/0.0.0.0:7448"], "identity": ident})
    with pytest.raises(BenchConfigError, match=_refusal("tcp/0.0.0.0:7448", "listen")):
        load_bench_config(listen)


def test_worker_serve_exits_with_the_reason(tmp_path: Path, creds: Path) -> None:
    """From the bench YAML and from ``--zenoh-connect``: exit 2, the reason on stderr."""
    ident = str(creds / WORKER)
    bad = _bench_yaml(tmp_path, {"mode": "client", "connect": [OFF[0]], "identity": ident})
    good = _bench_yaml(tmp_path, {"connect": [f"tcp/127.0.0.1:{free_port()}"],
                                  "listen": [f"tcp/127.0.0.1:{free_port()}"],
                                  "identity": ident})
    serve = [sys.executable, "-m", "realtime_worker", "serve", "--max-s", "1", "--config"]
    for cmd, ep in (([*serve, str(bad)], OFF[0]),
                    ([*serve, str(good), "--zenoh-mode", "client", "--zenoh-connect", OFF[1]],
                     OFF[1])):
        r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=150,
                           env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin",
                                "HEVBENCH_PURE_PYTHON": "1"})
        assert r.returncode == 2, r.stderr[-3000:]
        assert re.search(_refusal(ep, "connect"), r.stderr), r.stderr[-3000:]
        assert "Traceback" not in r.stderr
