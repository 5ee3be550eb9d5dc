"""Start the backend (which starts its Rerun process) plus any extra processes, e.g. a worker.

Boundary: process management only. `launch()` first checks that every configured port is free
(`PortInUse` names the port and its holder), then starts each child in its own session with a
parent-death signal (SIGTERM when the launcher dies, even by SIGKILL), waits for /api/health to
answer with this start's boot id (a stale backend on the same port does not count) and for the
backend's first-login line (``FIRST_LOGIN <url>``, or ``-`` with users, on its stdout), then
for each extra process to print its READY line, and returns a `Launched` handle whose `stop()`
ends them one by one in reverse order (workers first, so the backend still records how their
runs ended; SIGTERM, then SIGKILL of the process group after a grace period) - also used by
tests, so nothing outlives them. Zenoh is authenticated by default: before the backend starts,
`with_zenoh_identities` makes the credentials of the backend and of each worker it starts (in
``<data_dir>/zenoh/``) and hands each worker its own identity folder.
`python -m backend.launcher [-- worker command ...]` is the README's run command: once all is
ready it prints the console URL and, on a first start, the one-time login link as its last
line (once: the token works once). It exits 1 when a child fails at start or dies on its own,
3 when a port is taken.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import ssl
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from backend.procs import PortInUse, check_ports_free, die_with_parent, tcp_endpoint
from backend.security import FIRST_LOGIN_MARK, first_login_banner
from backend.settings import Settings, check_bind
from backend.zenoh_identity import configured, credentials_dir, with_default_identity
from realtime_worker.io import zenoh_auth

READY_LINE = "READY"  # what `python -m realtime_worker serve` prints once it serves


class ChildFailed(RuntimeError):
    """A child process exited or never became ready during start."""


def settings_env(settings: Settings) -> dict[str, str]:
    """HEVBENCH_* variables that reproduce `settings` in a child process."""
    env: dict[str, str] = {}
    for name, value in settings.model_dump(mode="json").items():
        if value is None:  # unset optional setting: the child's default is None too
            continue
        key = f"HEVBENCH_{name.upper()}"
        env[key] = json.dumps(value) if isinstance(value, (list, dict, bool)) else str(value)
    return env


@dataclass
class Launched:
    settings: Settings
    procs: list[tuple[str, subprocess.Popen[bytes]]] = field(default_factory=list)
    # the one-time login link of a first start (no users yet), for `main` to print last
    first_login_url: str | None = None

    @property
    def url(self) -> str:
        return f"{self.settings.scheme}://{self.settings.host}:{self.settings.port}"

    def alive(self) -> dict[str, bool]:
        return {name: p.poll() is None for name, p in self.procs}

    def exited(self) -> list[tuple[str, int]]:
        """Children that have ended (name, exit code)."""
        return [(name, p.returncode) for name, p in self.procs if p.poll() is not None]

    def stop(self, grace_s: float = 20.0) -> None:
        # One at a time, reverse order: a worker safe-stops its run and publishes the final
        # status while the backend still listens; the backend then stops its Rerun process
        # itself (flushing its streams first), so only the child's pid gets SIGTERM.
        for _, proc in reversed(self.procs):
            if proc.poll() is None:
                try:
                    proc.send_signal(signal.SIGTERM)
                except ProcessLookupError:
                    pass
                try:
                    proc.wait(timeout=grace_s)
                except subprocess.TimeoutExpired:
                    pass
            _signal_group(proc, signal.SIGKILL)  # whatever is left in its session
            proc.wait(timeout=5)


def _signal_group(proc: subprocess.Popen[bytes], sig: signal.Signals) -> None:
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


# The launcher's own child on this machine: its boot id, not its certificate (made for the
# addresses browsers use, perhaps not this one), proves which backend answered.
_OWN_CHILD_TLS = ssl.create_default_context()
_OWN_CHILD_TLS.check_hostname = False
_OWN_CHILD_TLS.verify_mode = ssl.CERT_NONE


def _healthy(url: str, boot_id: str) -> bool:
    """/api/health answered by the backend of this start (its boot id), not any backend."""
    try:
        with urllib.request.urlopen(f"{url}/api/health", timeout=1.0,
                                    context=_OWN_CHILD_TLS) as resp:
            if resp.status != 200:
                return False
            return bool(json.loads(resp.read()).get("boot_id") == boot_id)
    except (urllib.error.URLError, OSError, ValueError):
        return False


def worker_ports(cmd: Sequence[str]) -> list[tuple[str, int, str]]:
    """The zenoh listen ports a `realtime_worker serve --config X` command will bind."""
    args = list(cmd)
    listen: list[str] = [args[i + 1] for i, a in enumerate(args[:-1]) if a == "--zenoh-listen"]
    if not listen and "--config" in args[:-1]:
        from realtime_worker.io.zenoh_config import bench_file_endpoints

        try:
            listen = list(bench_file_endpoints(args[args.index("--config") + 1]).listen)
        except (OSError, ValueError):
            return []  # the worker itself reports a bad config, with its own message
    out: list[tuple[str, int, str]] = []
    for ep in listen:
        hp = tcp_endpoint(ep)
        if hp is not None:
            out.append((hp[0], hp[1], "worker zenoh"))
    return out


def _worker_bench(cmd: Sequence[str]) -> str | None:
    """The bench of a `realtime_worker serve --config X` command whose zenoh identity is left
    to the launcher (none given on its command line or in its bench file), else None."""
    args = list(cmd)
    if ("serve" not in args or "--config" not in args[:-1]
            or {"--zenoh-identity", "--zenoh-insecure-loopback"} & set(args)):
        return None
    from realtime_worker.io import yaml_unique
    from realtime_worker.io.zenoh_config import bench_file_endpoints

    path = args[args.index("--config") + 1]
    try:
        z = bench_file_endpoints(path)
        bench = (yaml_unique.safe_load(Path(path).read_text(encoding="utf-8")) or {})["bench"]
        zenoh_auth.worker_identity(str(bench))
    except (OSError, ValueError, KeyError, TypeError):
        return None  # the worker itself reports a bad config, with its own message
    if z.identity is not None or z.credentials is not None or z.insecure_loopback:
        return None
    return str(bench)


def with_zenoh_identities(settings: Settings, extra: Sequence[Sequence[str]]
                          ) -> tuple[Settings, list[list[str]]]:
    """The backend's default zenoh identity (``backend/zenoh_identity.py``) and one for the
    worker of each `extra` serve command, made before the backend reads its dictionary; each
    worker gets its own identity folder only. An unauthenticated backend (explicit choice)
    starts its workers unauthenticated on loopback too."""
    benches = {i: b for i, cmd in enumerate(extra) if (b := _worker_bench(cmd)) is not None}
    if settings.zenoh_insecure is not None:
        flag = ["--zenoh-insecure-loopback"]
        return settings, [[*cmd, *(flag if i in benches else [])] for i, cmd in enumerate(extra)]
    if configured(settings):
        return settings, [list(cmd) for cmd in extra]
    settings = with_default_identity(settings, list(benches.values()))
    folder = credentials_dir(settings)
    return settings, [
        [*cmd, *(["--zenoh-identity", str(folder / zenoh_auth.worker_identity(benches[i]))]
                 if i in benches else [])] for i, cmd in enumerate(extra)]


def configured_ports(settings: Settings,
                     extra: Sequence[Sequence[str]] = ()) -> list[tuple[str, int, str]]:
    ports = [(settings.host, settings.port, "backend HTTP")]
    for ep in settings.zenoh_listen:
        hp = tcp_endpoint(ep)
        if hp is not None:
            ports.append((hp[0], hp[1], "backend zenoh"))
    if settings.rerun_enabled:
        ports += [(settings.rerun_bind, settings.rerun_grpc_port, "rerun gRPC"),
                  (settings.rerun_bind, settings.rerun_web_port, "rerun web viewer")]
    for cmd in extra:
        ports += worker_ports(cmd)
    return ports


def _forward(stream: IO[bytes], marks: Mapping[str, Callable[[str], None]]) -> None:
    """Copy a child's stdout to ours (line by line). A line that is one of ``marks`` (or starts
    with it and a space) is not copied: its callback gets the rest of the line."""
    for raw in iter(stream.readline, b""):
        line = raw.decode(errors="replace")
        text = line.strip()
        mark = next((m for m in marks if text == m or text.startswith(m + " ")), None)
        if mark is not None:
            marks[mark](text[len(mark):].strip())
            continue
        try:
            sys.stdout.write(line)
            sys.stdout.flush()
        except (OSError, ValueError):
            pass
    stream.close()


def _watch_stdout(proc: subprocess.Popen[bytes], name: str,
                  marks: Mapping[str, Callable[[str], None]]) -> None:
    assert proc.stdout is not None
    threading.Thread(target=_forward, args=(proc.stdout, marks), name=f"out-{name}",
                     daemon=True).start()


def _start_extra(cmd: Sequence[str], env: dict[str, str], name: str, launched: Launched,
                 ready_line: str | None, timeout_s: float) -> None:
    proc = subprocess.Popen(list(cmd), env=env, start_new_session=True,
                            stdout=subprocess.PIPE if ready_line else None,
                            preexec_fn=die_with_parent())
    launched.procs.append((name, proc))
    if ready_line is None:
        return
    ready = threading.Event()
    _watch_stdout(proc, name, {ready_line: lambda _rest: ready.set()})
    deadline = time.monotonic() + timeout_s
    while not ready.wait(0.1):
        if proc.poll() is not None:
            raise ChildFailed(f"{name} ({' '.join(cmd[:4])} ...) exited with code "
                              f"{proc.returncode} during start")
        if time.monotonic() > deadline:
            raise ChildFailed(f"{name} did not print {ready_line} within {timeout_s} s")


def launch(settings: Settings, extra: Sequence[Sequence[str]] = (),
           ready_timeout_s: float = 60.0, ready_line: str | None = READY_LINE) -> Launched:
    """Start the backend, then each `extra` command (waiting for its `ready_line` on stdout;
    None: do not wait). Raises `PortInUse` before starting anything, `ChildFailed` (all
    started children stopped again) when one exits or is not ready in time."""
    check_bind(settings)
    check_ports_free(configured_ports(settings, extra))
    settings, extra = with_zenoh_identities(settings, extra)
    settings = settings.model_copy(update={"boot_id": uuid.uuid4().hex,
                                           "first_login_handoff": True})
    env = {**os.environ, **settings_env(settings)}
    launched = Launched(settings)
    handed_over = threading.Event()

    def first_login(rest: str) -> None:
        launched.first_login_url = None if rest in ("", "-") else rest
        handed_over.set()

    try:
        backend = subprocess.Popen([sys.executable, "-m", "backend"], env=env,
                                   start_new_session=True, stdout=subprocess.PIPE,
                                   preexec_fn=die_with_parent())
        launched.procs.append(("backend", backend))
        _watch_stdout(backend, "backend", {FIRST_LOGIN_MARK: first_login})
        deadline = time.monotonic() + ready_timeout_s
        # The backend hands the first-login line over before it serves: once healthy, it is
        # in the pipe, and the wait ends as soon as the reader has it.
        while not (_healthy(launched.url, settings.boot_id) and handed_over.wait(
                max(0.0, min(5.0, deadline - time.monotonic())))):
            if backend.poll() is not None:
                raise ChildFailed(f"backend exited with code {backend.returncode} during start")
            if time.monotonic() > deadline:
                raise ChildFailed(f"backend not healthy within {ready_timeout_s} s")
            time.sleep(0.1)
        for i, cmd in enumerate(extra):
            name = "worker" if "realtime_worker" in cmd else f"extra-{i}"
            _start_extra(cmd, env, name if len(extra) == 1 else f"{name}-{i}", launched,
                         ready_line, ready_timeout_s)
    except BaseException:
        launched.stop()
        raise
    return launched


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="start the hevbench backend and its viewer")
    parser.add_argument("extra", nargs="*", help="one more command to start, after --")
    args = parser.parse_args(argv)
    settings = Settings()
    stop = False

    def on_signal(_sig: int, _frame: object) -> None:
        nonlocal stop
        stop = True

    # Installed before the children start: Ctrl-C during start stops them in order too.
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        launched = launch(settings, [args.extra] if args.extra else [])
    except PortInUse as exc:
        print(f"hevbench: {exc}", file=sys.stderr)
        return 3
    except ChildFailed as exc:
        print(f"hevbench: not started: {exc}", file=sys.stderr)
        return 1
    print(f"hevbench console: {launched.url}/   (API reference: {launched.url}/docs)",
          flush=True)
    if settings.rerun_enabled:
        print(f"Rerun web viewer: {settings.rerun_web_url}")
        print(f"native viewer:    rerun {settings.rerun_grpc_url}", flush=True)
    if launched.first_login_url:  # last, where it is seen; once: the link works once
        print(f"\n{first_login_banner(launched.first_login_url)}", flush=True)
    rc = 0
    try:
        while not stop:
            died = launched.exited()
            if died:
                name, code = died[0]
                print(f"hevbench: {name} exited with code {code}; stopping the others",
                      file=sys.stderr)
                rc = 1
                break
            time.sleep(0.2)
    finally:
        launched.stop()
    return rc


if __name__ == "__main__":
    sys.exit(main())
