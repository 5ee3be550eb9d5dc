"""Helpers shared by the integration tests: free loopback ports, deadline waits, a Dask
scheduler and worker of a test's own."""

from __future__ import annotations

import contextlib
import hashlib
import random
import socket
import subprocess
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

import httpx

# Listen ports for test servers come from below the kernel's ephemeral range (Linux default
# 32768..60999): a port the OS handed out by bind(0) is an ephemeral one, which any outgoing
# connection may take as its source port before the server binds it, including a worker that
# keeps re-connecting to that very port (a TCP self-connect holds it). Measured once in the
# full suite: "Address already in use" on a zenoh listener picked that way.
_PORT_RANGE = (20000, 32000)
_rng = random.Random()
_handed_out: set[int] = set()  # never the same port twice in one test process


def free_port() -> int:
    """A loopback port outside the ephemeral range that nobody listens on right now."""
    for _ in range(200):
        port = _rng.randint(*_PORT_RANGE)
        if port in _handed_out:
            continue
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
        _handed_out.add(port)
        return port
    raise RuntimeError(f"no free loopback port in {_PORT_RANGE} after 200 tries")


def wait_for(cond: Callable[[], Any], timeout_s: float, what: str, poll_s: float = 0.02) -> Any:
    """Poll ``cond`` until it returns something truthy (returned) or the deadline passes."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(poll_s)


def start_args(cycle: str | Path, run_id: str | None = None, fmu_file: Path | None = None,
               fmu_mapping_file: Path | None = None, **spec: Any) -> dict[str, Any]:
    """A worker start request's args: the RunSpec of a library cycle name, or of a cycle CSV
    (sent as its content in the request's cycle_csv, named by its stem; ``path.csv@0:10``
    slices it); ``fmu_file`` with ``fmu_mapping_file``: an FMU as the backend's store sends
    it (spec.fmu its sha256, fmu_bytes, fmu_mapping). The worker reads no path."""
    text = str(cycle)
    path, at, cut = text.partition("@")
    args: dict[str, Any] = {}
    if path.endswith(".csv"):
        args["cycle_csv"] = Path(path).read_text()
        text = Path(path).stem + (at + cut)
    if spec.get("pace") != "accelerated":
        spec.pop("speed_factor", None)
    if fmu_file is not None:
        assert fmu_mapping_file is not None
        args["fmu_bytes"] = Path(fmu_file).read_bytes()
        args["fmu_mapping"] = Path(fmu_mapping_file).read_text()
        spec["fmu"] = hashlib.sha256(args["fmu_bytes"]).hexdigest()
    args["spec"] = {"cycle": text, **spec}
    if run_id is not None:
        args["run_id"] = run_id
    return args


def backend_healthy(base_url: str, **client: Any) -> bool:
    """``GET {base_url}/api/health`` answers 200; False while the backend does not listen yet.
    ``client``: more httpx arguments (e.g. ``verify`` with the site's CA)."""
    try:
        return httpx.get(f"{base_url}/api/health", timeout=1, **client).status_code == 200
    except httpx.HTTPError:
        return False


def stop_processes(procs: Iterable[subprocess.Popen[Any]], timeout_s: float = 5.0) -> None:
    """Each process still running: SIGTERM, and SIGKILL if it has not ended ``timeout_s``
    later."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)


def dask_pem_files(tmp_path: Path) -> dict[str, str]:
    """A CA-signed certificate and key of their own (``Security.temporary``), as the files the
    ``dask`` commands take: {"ca", "cert", "key"} -> path."""
    from dask.distributed import Security

    sec = Security.temporary()
    files = {"ca": sec.tls_ca_file, "cert": sec.tls_client_cert, "key": sec.tls_client_key}
    out = {}
    for name, pem in files.items():
        f = tmp_path / f"{name}.pem"
        f.write_text(str(pem))
        f.chmod(0o600)
        out[name] = str(f)
    return out


@contextlib.contextmanager
def dask_tls_cluster(tmp_path: Path, cwd: Path) -> Iterator[tuple[str, dict[str, str]]]:
    """A ``dask scheduler`` and one ``dask worker`` (processes, loopback, TLS with the
    certificate files of ``dask_pem_files``, no dashboards), up once the worker has
    registered: yields (scheduler address, the files); both stopped at the end."""
    import sys

    from dask.distributed import Client, Security

    pem = dask_pem_files(tmp_path)
    tls = ["--tls-ca-file", pem["ca"], "--tls-cert", pem["cert"], "--tls-key", pem["key"]]
    port = free_port()
    addr = f"tls://127.0.0.1:{port}"
    dask_bin = str(Path(sys.executable).parent / "dask")
    procs = [subprocess.Popen([dask_bin, "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--no-dashboard", "--protocol", "tls", *tls],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen([dask_bin, "worker", addr, "--host", "127.0.0.1",
                                       "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                                       "--death-timeout", "60", *tls], cwd=cwd,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        sec = Security(require_encryption=True, tls_ca_file=pem["ca"],
                       tls_client_cert=pem["cert"], tls_client_key=pem["key"])

        def one_worker() -> bool:
            try:
                with Client(addr, timeout=5, security=sec) as c:
                    return len(c.scheduler_info()["workers"]) == 1
            except OSError:
                return False

        wait_for(one_worker, 60.0, "the dask worker registered", poll_s=0.5)
        yield addr, pem
    finally:
        stop_processes(reversed(procs), 15.0)
