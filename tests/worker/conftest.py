"""Real worker processes for the integration tests: ``python -m realtime_worker serve`` with a
test bench config (random loopback ports, tmp data dir, no SCHED_FIFO on the shared machine,
fault injection on), reached through the backend's own ``ZenohLink``."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml  # type: ignore[import-untyped]

from backend.zenoh_link import ZenohLink
from realtime_worker import contract as c
from realtime_worker.io import zenoh_auth
from realtime_worker.io.zenoh_config import ZenohSettings
from tests.helpers import free_port, start_args, wait_for

ROOT = Path(__file__).resolve().parents[2]
BENCH = "virtual"
VEHICLE = "golf_gte_p2"




wait_until = wait_for  # the name these tests use


def write_cycle(path: Path, duration_s: int = 24) -> Path:
    """A small urban trace: stand, accelerate to 50 km/h, cruise, brake, stand."""
    pts = [(0, 0), (2, 0), (10, 50), (16, 50), (22, 0), (duration_s, 0)]
    lines = ["time_s,speed_kmh"]
    for t in range(duration_s + 1):
        for (t0, v0), (t1, v1) in zip(pts, pts[1:], strict=False):
            if t0 <= t <= t1:
                lines.append(f"{t},{v0 + (v1 - v0) * (t - t0) / (t1 - t0):.3f}")
                break
    path.write_text("\n".join(lines) + "\n")
    return path


class Collector:
    """Everything the link receives, for deadline waits from the test thread."""

    def __init__(self, link: ZenohLink) -> None:
        self.lock = threading.Lock()
        self.status: list[c.Status] = []
        self.events: list[c.Event] = []
        self.telemetry: list[c.TelemetryBatch] = []
        link.on_status(lambda b, s: self._add(self.status, s))
        link.on_event(lambda b, e: self._add(self.events, e))
        link.on_telemetry(lambda b, t: self._add(self.telemetry, t))

    def _add(self, lst: list[Any], item: Any) -> None:
        with self.lock:
            lst.append(item)

    def last_status(self) -> c.Status | None:
        with self.lock:
            return self.status[-1] if self.status else None

    def state_is(self, *states: c.RunState, run_id: str | None = None) -> bool:
        s = self.last_status()
        return s is not None and s.state in states and (run_id is None or s.run_id == run_id)

    def events_of(self, run_id: str | None = None) -> list[c.Event]:
        with self.lock:
            return [e for e in self.events if run_id is None or e.run_id == run_id]


class WorkerProc:
    def __init__(self, cfg_path: Path, data_dir: Path, log_path: Path,
                 max_s: float = 150.0) -> None:
        self.cfg_path, self.data_dir, self.log_path = cfg_path, data_dir, log_path
        self.max_s = max_s  # the worker stops by itself after this, whatever the test does
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        self._log = open(self.log_path, "ab")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "realtime_worker", "serve", "--config", str(self.cfg_path),
             "--max-s", str(self.max_s), "--log-level", "WARNING"],
            cwd=ROOT, env=env, stdout=self._log, stderr=subprocess.STDOUT)

    def signal(self, sig: int) -> None:
        assert self.proc is not None
        self.proc.send_signal(sig)

    def wait(self, timeout_s: float) -> int:
        assert self.proc is not None
        return self.proc.wait(timeout_s)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        if hasattr(self, "_log"):
            self._log.close()

    def log_text(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""


class Rig:
    """One worker process + one backend ZenohLink on fresh loopback ports."""

    def __init__(self, tmp: Path, max_s: float = 150.0, **cfg_changes: Any) -> None:
        self.tmp = tmp
        self.backend_port, self.worker_port = free_port(), free_port()
        self.data_dir = tmp / "data"
        cfg = yaml.safe_load((ROOT / "configs/benches/virtual.yaml").read_text())
        cfg["link"]["channel"] = f"test-{os.getpid()}-{self.worker_port}"
        # zenoh identities: the link as backend, the worker process as worker-<bench>
        self.creds = tmp / "zenoh"
        zenoh_auth.init_credentials(self.creds, ["backend", zenoh_auth.worker_identity(BENCH)])
        cfg["zenoh"] = {"connect": [f"tcp/127.0.0.1:{self.backend_port}"],
                        "listen": [f"tcp/127.0.0.1:{self.worker_port}"],
                        "identity": str(self.creds / zenoh_auth.worker_identity(BENCH))}
        cfg["data_dir"] = str(self.data_dir)
        # Shared 2-core machine: no SCHED_FIFO, affinity or mlockall in tests.
        cfg["loop"]["realtime"] = {"cpu_affinity": None, "sched_fifo": False,
                                   "lock_memory": False}
        cfg["allow_fault_injection"] = True
        for k, v in cfg_changes.items():
            cfg[k] = v
        self.cfg_path = tmp / "bench.yaml"
        self.cfg_path.write_text(yaml.safe_dump(cfg))
        self.link = ZenohLink(ZenohSettings(
            listen=(f"tcp/127.0.0.1:{self.backend_port}",),
            **zenoh_auth.identity_settings(self.creds / "backend")))
        self.link.start()
        self.col = Collector(self.link)
        self.worker = WorkerProc(self.cfg_path, self.data_dir, tmp / "worker.log", max_s)

    def start_worker(self) -> None:
        self.worker.start()
        try:
            wait_until(lambda: self.link.benches().get(BENCH) is not None
                       and self.link.benches()[BENCH].alive, 30.0, "worker liveliness")
            wait_until(lambda: self.col.last_status() is not None, 10.0, "first status")
        except AssertionError:
            raise AssertionError("worker did not come up:\n" + self.worker.log_text()) from None

    def call(self, method: str, payload: dict[str, Any] | None = None,
             timeout_s: float = 5.0) -> c.RpcReply:
        return self.link.call(BENCH, method, payload, timeout_s=timeout_s, caller="test")

    def fault(self, kind: str) -> c.RpcReply:
        return self.link.call_raw(BENCH, c.FAULT_METHOD, c.encode_fault_request(kind),
                                  timeout_s=5.0)

    def start_run(self, cycle: str, **kw: Any) -> str:
        args = start_args(cycle, **{"vehicle": VEHICLE, "pace": "accelerated",
                                    "speed_factor": 4.0, **kw})
        rep = self.call("start", args)
        assert rep.ok, rep.error
        return str(rep.result["run_id"])

    def wait_state(self, run_id: str, *states: c.RunState, timeout_s: float = 60.0) -> c.Status:
        try:
            wait_until(lambda: self.col.state_is(*states, run_id=run_id), timeout_s,
                       f"run {run_id} in {[s.value for s in states]}")
        except AssertionError:
            raise AssertionError(f"last status {self.col.last_status()}\n"
                                 + self.worker.log_text()[-3000:]) from None
        s = self.col.last_status()
        assert s is not None
        return s

    def close(self) -> None:
        try:
            self.worker.stop()
        finally:
            self.link.stop()


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = Rig(tmp_path)
    try:
        r.start_worker()
        yield r
    finally:
        r.close()


@pytest.fixture
def cycle_csv(tmp_path: Path) -> Path:
    return write_cycle(tmp_path / "urban24.csv").resolve()


def inprocess_worker(tmp: Path, **changes: Any) -> Any:
    """A ``Worker`` in this process (for tests that look at its run objects afterwards) on
    the virtual bench config: own CAN channel and loopback ports, no SCHED_FIFO; ``changes``
    update top-level sections key by key (e.g. ``recorder={"queue_rows": 100}``)."""
    from realtime_worker.runtime.bench_config import load_bench_config
    from realtime_worker.runtime.worker import Worker

    raw = yaml.safe_load((ROOT / "configs/benches/virtual.yaml").read_text())
    raw["loop"]["realtime"] = {"cpu_affinity": None, "sched_fifo": False, "lock_memory": False}
    raw["link"]["channel"] = f"inproc-{os.getpid()}-{free_port()}"
    raw["zenoh"] = {"connect": [f"tcp/127.0.0.1:{free_port()}"],
                    "listen": [f"tcp/127.0.0.1:{free_port()}"]}
    raw["data_dir"] = str(tmp / "data")
    for section, values in changes.items():
        raw[section] = {**raw.get(section, {}), **values}
    return Worker(load_bench_config(ROOT / "configs/benches/virtual.yaml", **raw))
