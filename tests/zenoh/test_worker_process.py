"""The worker side in its own process: liveliness over a process boundary, rpc, SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from backend.zenoh_link import ZenohLink
from realtime_worker import contract as c

from .conftest import SCHEMA, backend_settings, free_port, wait_until

ROOT = Path(__file__).resolve().parents[2]


def spawn(bench: str, backend_port: int) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen(
        [sys.executable, "-m", "tests.zenoh._worker_proc", bench, str(backend_port),
         str(free_port())], cwd=ROOT, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
        text=True)
    assert p.stdout is not None
    line = p.stdout.readline()  # bounded: the child prints READY or exits (EOF)
    assert line.strip() == "READY", f"worker did not start: {line!r}"
    return p


@pytest.fixture
def procs() -> Iterator[list[subprocess.Popen[str]]]:
    started: list[subprocess.Popen[str]] = []
    yield started
    for p in started:
        if p.poll() is None:
            p.kill()
        p.wait(10)


def test_worker_process_kill_goes_offline(link: ZenohLink, backend_port: int,
                                          procs: list[subprocess.Popen[str]]) -> None:
    changes: list[tuple[str, bool, float]] = []
    statuses: list[c.Status] = []
    events: list[c.Event] = []
    seqs: list[int] = []
    link.on_liveliness(lambda b, a: changes.append((b, a, time.monotonic())))
    link.on_status(lambda b, s: statuses.append(s))
    link.on_event(lambda b, e: events.append(e))
    link.on_telemetry(lambda b, t: seqs.append(t.seq))
    p = spawn("proc1", backend_port)
    procs.append(p)
    wait_until(lambda: ("proc1", True) in [(b, a) for b, a, _ in changes], 10, "alive")
    wait_until(lambda: len(statuses) >= 3 and len(seqs) >= 5, 10, "status and telemetry")
    # no status lost once heard: consecutive numbers (a status published while the worker's
    # session had not yet learnt of this subscriber, seq 0 under load, is never received)
    first = statuses[0].seq
    assert first < 10 and [s.seq for s in statuses] == list(range(first, first + len(statuses)))
    assert seqs == sorted(seqs)
    assert link.get_schema("proc1", 2.0) == SCHEMA
    rep = link.call("proc1", "get_params", {}, timeout_s=2.0)
    assert rep.ok and rep.result == {"soc_target": 0.6, "driver_kp": 2.0, "gearbox": "dct"}
    rep = link.call("proc1", "start", {"spec": {"cycle": "nedc"}}, timeout_s=2.0)
    assert rep == c.reply_ok({"state": "running"})
    rep = link.call("proc1", "start", {"spec": {"cycle": "nedc"}}, timeout_s=2.0)
    assert rep.error is not None and rep.error.code == c.ErrorCode.REFUSED
    wait_until(lambda: any(e.kind is c.EventKind.TRANSITION for e in events), 5, "event")
    wait_until(lambda: statuses[-1].state is c.RunState.RUNNING, 5, "running status")

    killed_at = time.monotonic()
    p.send_signal(signal.SIGKILL)
    # Issue 4: a bench that disappears is shown offline within 2 s.
    wait_until(lambda: ("proc1", False) in [(b, a) for b, a, _ in changes], 2.0,
               "offline after SIGKILL")
    assert not link.benches()["proc1"].alive
    assert [t for b, a, t in changes if not a][0] - killed_at < 2.0
    rep = link.call("proc1", "stop", {}, timeout_s=1.0)
    assert rep.error is not None and rep.error.code == c.ErrorCode.UNAVAILABLE


def test_backend_started_after_worker_sees_it(procs: list[subprocess.Popen[str]]) -> None:
    """Liveliness history: a backend that starts late still lists an already-running worker."""
    port = free_port()
    procs.append(spawn("early", port))  # nothing listens on `port` yet: worker runs alone
    changes: list[tuple[str, bool]] = []
    lk = ZenohLink(backend_settings(port))
    lk.on_liveliness(lambda b, a: changes.append((b, a)))
    lk.start()
    try:
        wait_until(lambda: ("early", True) in changes, 10, "late backend sees worker")
        assert lk.get_schema("early", 2.0).channel_names == ("speed_m_s", "soc",
                                                             "ice_torque_nm")
    finally:
        lk.stop()
    assert procs[0].stdin is not None
    procs[0].stdin.close()  # the clean way out: the worker stops on stdin EOF
    assert procs[0].wait(10) == 0


def test_hung_worker_goes_offline_by_lease_and_comes_back(
        link: ZenohLink, backend_port: int, procs: list[subprocess.Popen[str]]) -> None:
    """SIGSTOP keeps the socket open (no FIN): only the link lease can notice."""
    changes: list[tuple[str, bool]] = []
    link.on_liveliness(lambda b, a: changes.append((b, a)))
    p = spawn("hung", backend_port)
    procs.append(p)
    wait_until(lambda: changes == [("hung", True)], 10, "alive")
    p.send_signal(signal.SIGSTOP)
    try:
        wait_until(lambda: changes[-1] == ("hung", False), 2.0, "offline within 2 s of a hang")
    finally:
        p.send_signal(signal.SIGCONT)
    wait_until(lambda: changes[-1] == ("hung", True), 10, "back after SIGCONT")
    assert link.call("hung", "get_params", {}, timeout_s=2.0).ok
