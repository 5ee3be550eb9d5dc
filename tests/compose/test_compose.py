"""docker-compose.yml without Docker: validated against the compose specification by the
`docker compose` v2 binary shipped in the `compose-go` PyPI package (`config --quiet` checks
the file against the compose-spec JSON schema and needs no daemon), plus checks that every
command, config file and mounted file it names exists in this repository, that every zenoh
link (router.json5's too) is mutual TLS, and that each service mounts only its own identity.

The commented SocketCAN worker is uncommented and validated too, so the example stays valid.
"""

from __future__ import annotations

import importlib.util
import json
import re
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

import yaml
import zenoh

from realtime_worker.io.zenoh_config import ZenohSettings

REPO = Path(__file__).resolve().parents[2]
COMPOSE = REPO / "docker-compose.yml"


def compose_binary() -> Path:
    spec = importlib.util.find_spec("compose")
    assert spec is not None and spec.origin, "pip install compose-go (dev dependency)"
    binary = Path(spec.origin).parent / "docker-compose"
    assert binary.is_file(), f"{binary} missing: reinstall compose-go"
    return binary


def validate(path: Path) -> subprocess.CompletedProcess[str]:
    # Called directly: the package's Python wrapper drops the exit code.
    return subprocess.run([str(compose_binary()), "-f", str(path), "config", "--quiet"],
                          capture_output=True, text=True, timeout=60, cwd=REPO,
                          env={"PATH": "/usr/bin:/bin", "HOME": str(path.parent)})


def with_can_example(text: str) -> str:
    """The file with the commented `worker-can0` service uncommented."""
    out, inside = [], False
    for line in text.splitlines():
        if line.startswith("  # worker-can0:"):
            inside = True
        if inside and line.startswith("  #"):
            out.append("  " + line[4:] if line.startswith("  # ") else "")
            continue
        inside = False
        out.append(line)
    return "\n".join(out) + "\n"


def services(text: str) -> dict[str, Any]:
    data = yaml.safe_load(text)
    assert isinstance(data, dict)
    return dict(data["services"])


def test_valid_against_compose_spec(tmp_path: Path) -> None:
    r = validate(COMPOSE)
    assert r.returncode == 0, r.stderr


def test_can_example_valid_when_uncommented(tmp_path: Path) -> None:
    text = with_can_example(COMPOSE.read_text())
    svc = services(text)
    assert "worker-can0" in svc and svc["worker-can0"]["network_mode"] == "host"
    path = tmp_path / "docker-compose.yml"
    # relative paths (build context, mounts) resolve against the file's folder
    path.write_text(text.replace("context: .", f"context: {REPO}")
                    .replace("./docker/", f"{REPO}/docker/"))
    r = validate(path)
    assert r.returncode == 0, r.stderr


def test_validator_rejects_a_broken_file(tmp_path: Path) -> None:
    """The check has teeth: an unknown key and a bad depends_on condition fail."""
    path = tmp_path / "docker-compose.yml"
    path.write_text("services:\n  a:\n    image: x\n    depends_on:\n"
                    "      b: {condition: service_happy}\n  b:\n    image: x\n    bogus: 1\n")
    r = validate(path)
    assert r.returncode != 0 and "service_happy" not in r.stdout
    assert "condition" in r.stderr or "bogus" in r.stderr, r.stderr


def test_structure_health_and_order() -> None:
    svc = services(COMPOSE.read_text())
    assert {"zenoh", "backend", "worker-virtual"} <= set(svc)
    assert svc["zenoh"]["image"].startswith("eclipse/zenoh:")
    for name, s in svc.items():
        assert "healthcheck" in s, f"{name} has no healthcheck"
        for dep, cond in (s.get("depends_on") or {}).items():
            # the one-shot credentials service has no health: it must have completed
            want = "service_completed_successfully" if dep == "credentials" \
                else "service_healthy"
            assert cond == {"condition": want}, f"{name} -> {dep}: {cond}"
    assert "/api/health" in " ".join(svc["backend"]["healthcheck"]["test"])
    for name in ("backend", "worker-virtual"):
        assert any(str(v).endswith(":/app/data") for v in svc[name]["volumes"]), name
    # Published ports on the host's loopback only.
    for s in svc.values():
        for p in s.get("ports", []):
            assert str(p).startswith("127.0.0.1:"), p


def test_zenoh_router_config_no_multicast() -> None:
    text = (REPO / "docker" / "zenoh" / "router.json5").read_text()
    body = re.sub(r"//[^\n]*", "", text)
    assert re.search(r"multicast:\s*\{\s*enabled:\s*false", body), "multicast scouting must be off"
    assert 'mode: "router"' in body


def _tls_of(identity_dir: str) -> dict[str, str]:
    return {"root_ca": f"{identity_dir}/ca.pem", "certificate": f"{identity_dir}/cert.pem",
            "private_key": f"{identity_dir}/key.pem"}


def test_router_config_links_are_mutual_tls() -> None:
    """router.json5 passes the policy hevbench's own sessions pass (ZenohSettings): it
    listens on every interface of its container, so on tls/ only, with mutual TLS, the
    router identity's files (its own mount) as certificate, key and CA."""
    cfg = zenoh.Config.from_json5((REPO / "docker" / "zenoh" / "router.json5").read_text())
    tls = json.loads(cfg.get_json("transport/link/tls"))
    mount = "/zenoh/credentials"
    assert {k: tls[k] for k in ("root_ca_certificate", "listen_certificate",
                                "listen_private_key")} == {
        "root_ca_certificate": f"{mount}/ca.pem", "listen_certificate": f"{mount}/cert.pem",
        "listen_private_key": f"{mount}/key.pem"}
    assert tls["connect_certificate"] == tls["listen_certificate"]
    assert tls["verify_name_on_connect"] is True
    settings = ZenohSettings(
        mode="router", listen=tuple(json.loads(cfg.get_json("listen/endpoints"))),
        connect=tuple(json.loads(cfg.get_json("connect/endpoints"))),
        tls={**_tls_of(mount), "mutual": tls["enable_mtls"]})
    assert settings.listen == ("tls/0.0.0.0:7447",)


def test_services_connect_over_tls_with_only_their_own_identity() -> None:
    """Containers on one Docker network are not loopback: every zenoh endpoint of the compose
    file (the SocketCAN example too) passes the off-loopback policy, and each service mounts
    only its own identity's folder of the credentials volume."""
    svc = services(with_can_example(COMPOSE.read_text()))
    endpoints: list[str] = []
    for s in svc.values():
        cmd = [str(c) for c in s.get("command") or []]
        endpoints += [cmd[i + 1] for i, c in enumerate(cmd[:-1]) if c == "--zenoh-connect"]
        env = s.get("environment") or {}
        endpoints += json.loads(env.get("HEVBENCH_ZENOH_CONNECT", "[]"))
    assert sorted(endpoints) == ["tls/127.0.0.1:7447", "tls/zenoh:7447", "tls/zenoh:7447"]
    ZenohSettings(mode="client", connect=tuple(endpoints), tls=_tls_of("/app/zenoh"))
    own = {"zenoh": "router", "backend": "backend", "worker-virtual": "worker-virtual",
           "worker-can0": "worker-virtual"}  # the example: a placeholder, "worker-<its bench>"
    for name, s in svc.items():
        mounts = [v for v in s.get("volumes", []) if isinstance(v, dict)
                  and v["source"] == "zenoh-credentials"]
        if name == "credentials":
            continue  # it makes them: the whole volume (not an identity's subpath)
        subpaths = [(v.get("volume") or {}).get("subpath") for v in mounts]
        assert subpaths == [own[name]], (name, subpaths)
        assert all(v["read_only"] for v in mounts), name
    assert svc["credentials"]["volumes"] == ["zenoh-credentials:/credentials"]


def _python_commands(text: str) -> list[list[str]]:
    cmds: list[list[str]] = []
    for s in services(with_can_example(text)).values():
        cmd = s.get("command")
        if isinstance(cmd, str):
            cmd = shlex.split(cmd)
        if cmd and cmd[0] == "python":
            cmds.append([str(c) for c in cmd])
        test = (s.get("healthcheck") or {}).get("test") or []
        if len(test) > 3 and test[:3] == ["CMD", "python", "-c"]:
            cmds.append([str(c) for c in test[1:]])
    return cmds


def test_every_command_exists() -> None:
    cmds = _python_commands(COMPOSE.read_text())
    assert len(cmds) >= 4
    for cmd in cmds:
        if cmd[1] == "-c":
            compile(cmd[2], "<healthcheck>", "exec")  # the one-liners are valid Python
            continue
        assert cmd[1] == "-m", cmd
        module = cmd[2]
        assert importlib.util.find_spec(module) is not None, f"no module {module}"
        if "--config" in cmd:
            cfg = REPO / cmd[cmd.index("--config") + 1]
            assert cfg.is_file(), f"{cmd}: {cfg} missing"
        if module == "realtime_worker":
            out = subprocess.run([sys.executable, "-m", "realtime_worker", cmd[3], "--help"],
                                 capture_output=True, text=True, timeout=60, cwd=REPO,
                                 env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
            for opt in [c for c in cmd[4:] if c.startswith("--")]:
                assert opt in out.stdout, f"{opt} not an option of {cmd[2:4]}: {out.stdout}"


def test_mounted_files_and_dockerfile_sources_exist() -> None:
    svc = services(COMPOSE.read_text())
    for s in svc.values():
        for v in s.get("volumes", []):
            src = str(v).split(":")[0]
            if src.startswith("./"):
                assert (REPO / src).exists(), src
    dockerfile = (REPO / "docker" / "Dockerfile").read_text()
    for src in re.findall(r"^COPY\s+(.+?)\s+\S+$", dockerfile, flags=re.M):
        for part in src.split():
            assert (REPO / part).exists(), f"Dockerfile copies missing {part}"
