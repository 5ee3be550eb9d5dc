"""Status and events the worker did not send change nothing in the backend: forged ones (no
liveliness token of that boot) and replayed ones (a seq already taken) are dropped and
counted; a bench named only by forged messages is never listed, and a bench that went away is
forgotten after ``bench_forget_s``. Real backend, real worker process, a plain zenoh session
with no credentials as the attacker (``trust_stack``)."""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Any

import pytest

from realtime_worker import contract as c
from tests.helpers import wait_for
from tests.security.trust_stack import (
    LONG_RUN,
    B,
    plain_session,
    publisher,
    real_stack,
    run_of,
    start_run,
)

pytestmark = pytest.mark.timeout(300)


def _capture(session: Any, key: str) -> list[bytes]:
    got: list[bytes] = []
    session.declare_subscriber(key, lambda s: got.append(s.payload.to_bytes()))
    return got


def test_forged_and_replayed_status_and_events_change_nothing(tmp_path: Path) -> None:
    with real_stack(tmp_path) as b, plain_session(b) as attacker:
        statuses = _capture(attacker, c.status_key(B))
        events = _capture(attacker, c.events_key(B))
        run_id = start_run(b, b.operator, LONG_RUN)
        running = wait_for(lambda: next(
            (raw for raw in statuses if c.decode_status(raw).state is c.RunState.RUNNING
             and c.decode_status(raw).run_id == run_id), None), 10.0, "a genuine status")
        pub_status = publisher(attacker, c.status_key(B))

        # A forged "aborted": before, it freed otto's lock and olga paused his run.
        pub_status.put(c.encode_status(c.Status(c.RunState.ABORTED, run_id=run_id,
                                                seq=10**9, wall_time_s=time.time())))
        time.sleep(1.5)
        assert run_of(b, run_id)["status"] == "running"
        assert b.bench(B)["locked_by"] == "otto"
        r = b.client.post(f"/api/benches/{B}/pause", headers=b.operator2)
        assert r.status_code == 409 and "locked by otto" in r.text

        # A replayed genuine "running" after otto paused: the run stays paused.
        assert b.client.post(f"/api/benches/{B}/pause", headers=b.operator).status_code == 200
        wait_for(lambda: run_of(b, run_id)["status"] == "paused", 10.0, "paused")
        for _ in range(3):
            pub_status.put(running)
        time.sleep(1.5)
        assert run_of(b, run_id)["status"] == "paused"
        assert b.bench(B)["status"]["state"] == "paused"

        # A forged critical alarm is not stored; a replayed genuine event is stored once.
        genuine = wait_for(lambda: next((raw for raw in events
                                         if c.decode_event(raw).run_id == run_id), None),
                           10.0, "a genuine event of the run")
        text = c.decode_event(genuine).text
        stored = sum(e["message"] == text for e in run_of(b, run_id)["events"])
        pub_event = publisher(attacker, c.events_key(B))
        pub_event.put(c.encode_event(c.Event(
            1.0, time.time(), c.EventKind.ALARM, c.Severity.CRITICAL,
            "battery thermal runaway", {"name": "battery_thermal_runaway"}, run_id,
            seq=10**9)))
        for _ in range(3):
            pub_event.put(genuine)
        time.sleep(1.5)
        detail = run_of(b, run_id)
        assert not [a for a in detail["alarms"] if a["name"] == "battery_thermal_runaway"]
        assert sum(e["message"] == text for e in detail["events"]) == stored

        health = b.client.get("/api/health").json()
        assert health["zenoh_untrusted"] >= 2 and health["zenoh_replayed"] >= 6, health
        # the genuine worker still drives the run
        assert b.client.post(f"/api/benches/{B}/abort", headers=b.operator).status_code == 200
        wait_for(lambda: run_of(b, run_id)["status"] == "aborted", 15.0, "aborted by otto")


def test_forged_bench_never_listed_and_a_vanished_bench_is_forgotten(tmp_path: Path) -> None:
    with real_stack(tmp_path, bench_forget_s=3.0) as b, plain_session(b) as attacker:
        pub_status = publisher(attacker, c.status_key("ghost"))
        pub_event = attacker.declare_publisher(c.events_key("ghost"))
        for seq in range(5):
            pub_status.put(c.encode_status(c.Status(c.RunState.IDLE, seq=seq)))
            pub_event.put(c.encode_event(c.Event(0.0, time.time(), c.EventKind.INFO,
                                                 c.Severity.INFO, "hello", seq=seq)))
            time.sleep(0.2)
        names = [v["name"] for v in b.client.get("/api/benches", headers=b.viewer).json()]
        assert names == [B]
        assert b.client.get("/api/benches/ghost", headers=b.viewer).status_code == 404

        b.procs[-1].send_signal(signal.SIGTERM)
        wait_for(lambda: b.bench(B).get("alive") is False, 15.0, "worker offline")
        wait_for(lambda: b.client.get(f"/api/benches/{B}", headers=b.viewer).status_code
                 == 404, 10.0, "the vanished bench forgotten")
        assert b.client.get("/api/benches", headers=b.viewer).json() == []
