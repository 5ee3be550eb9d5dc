"""docker-compose.yml without Docker: validated against the compose specification by the
`docker compose` v2 binary shipped in the `compose-go` PyPI package (`config --quiet` checks
the file against the compose-spec JSON schema and needs no daemon), plus checks that every
command, config file and mounted file it names exists in this repository.

The commented SocketCAN worker is uncommented and validated too, so the example stays valid.
"""

from __future__ import annotations

import importlib.util
import re
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

import yaml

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
