"""Telemetry drop-and-count: dropped batches show up as seq gaps counted by the backend link."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import zenoh

from backend.zenoh_link import ZenohLink
from realtime_worker import contract as c
from realtime_worker.io.zenoh_config import build_config
from realtime_worker.runtime.transport import WorkerTransport

from .conftest import SCHEMA, wait_until, worker_settings

ROW = np.array([1.0, 0.5, 100.0])
BOOT_A, BOOT_B = "aaaaaaaaaaaaaaaa", "bbbbbbbbbbbbbbbb"


def _batch(stream: str, seq: int) -> bytes:
    return c.encode_telemetry(c.TelemetryBatch(stream, seq, None, seq * 0.02, 0.001, 1,
                                               SCHEMA.hash, np.zeros((20, 3), np.float32)))


def test_gaps_in_published_seq_are_counted(link: ZenohLink, backend_port: int) -> None:
    s = zenoh.open(build_config(worker_settings(backend_port)))
    try:
        wait_until(lambda: len(s.info.peers_zid()) > 0, 5, "connected")
        # the backend takes telemetry only from the boot of the bench's newest token
        token = s.liveliness().declare_token(c.alive_key("g1", BOOT_A))
        wait_until(lambda: link.benches().get("g1") is not None, 5, "g1 alive")
        pub = s.declare_publisher(c.telemetry_key("g1"),
                                  congestion_control=zenoh.CongestionControl.BLOCK)
        for seq in (0, 1, 3, 4, 8):  # 2, 5, 6, 7 missing
            pub.put(_batch(BOOT_A, seq))
        wait_until(lambda: link.benches().get("g1") is not None
                   and link.benches()["g1"].telemetry_received == 5, 5, "5 batches")
        assert link.benches()["g1"].telemetry_missed == 4
        token.undeclare()  # a restarted worker: new boot and stream, counting starts afresh
        token = s.liveliness().declare_token(c.alive_key("g1", BOOT_B))
        wait_until(lambda: link.benches()["g1"].boot == BOOT_B, 5, "g1's new boot")
        for seq in (0, 1):
            pub.put(_batch(BOOT_B, seq))
        wait_until(lambda: link.benches()["g1"].telemetry_received == 7, 5, "7 batches")
        assert link.benches()["g1"].telemetry_missed == 4
        pub.undeclare()
        token.undeclare()
    finally:
        s.close()


class GatedTransport(WorkerTransport):
    """Holds telemetry puts until ``gate`` opens: a publisher thread that cannot keep up."""

    gate = threading.Event()

    def _put(self, topic: c.Topic, encode: Any, obj: Any) -> bool:
        if topic is c.Topic.TELEMETRY:
            self.gate.wait(10)
        return super()._put(topic, encode, obj)


def test_publisher_behind_drops_and_counts(link: ZenohLink, backend_port: int) -> None:
    seqs: list[int] = []
    statuses: list[c.Status] = []
    link.on_telemetry(lambda b, t: seqs.append(t.seq))
    link.on_status(lambda b, s: statuses.append(s))
    w = GatedTransport("gated", worker_settings(backend_port), lambda r: c.reply_ok(), SCHEMA,
                       pool_batches=4)
    GatedTransport.gate.clear()
    w.start()
    try:
        wait_until(lambda: "gated" in link.benches(), 5, "alive")
        for i in range(10 * 20):  # 10 batches while the thread is stuck on the first
            w.offer_telemetry(i * 0.001, ROW)
        dropped = w.stats.telemetry_dropped
        assert 6 <= dropped <= 7  # 4 buffers: 1 being filled, at most 3 (+1 in put) queued
        GatedTransport.gate.set()
        assert w.wait_idle(5)
        for i in range(20):  # one more batch after the jam: seq 10
            w.offer_telemetry(0.2 + i * 0.001, ROW)
        w.offer_status(c.Status(c.RunState.RUNNING))
        wait_until(lambda: 10 in seqs and len(statuses) == 1, 5, "batch 10 and a status")
        info = link.benches()["gated"]
        assert info.telemetry_received == 10 - dropped + 1
        assert info.telemetry_missed == dropped
        assert info.telemetry_received + info.telemetry_missed == 11
        assert statuses[0].telemetry_dropped == dropped  # the counter travels in the status
        assert w.stats.telemetry_sent + w.stats.telemetry_dropped == 11
    finally:
        GatedTransport.gate.set()
        w.close()


def test_slow_subscriber_every_batch_received_or_counted(link: ZenohLink,
                                                         backend_port: int) -> None:
    """A backend callback slower than the stream: whatever is lost (in the worker's pool or in
    zenoh's DROP queues) is counted as missed, nothing disappears unaccounted."""
    seqs: list[int] = []
    slow = threading.Event()

    def on_batch(bench: str, b: c.TelemetryBatch) -> None:
        seqs.append(b.seq)
        slow.wait(0.002)  # stands in for a slow consumer (never set)

    link.on_telemetry(on_batch)
    events: list[c.Event] = []
    link.on_event(lambda b, e: events.append(e))
    with WorkerTransport("slowsub", worker_settings(backend_port), lambda r: c.reply_ok(),
                         SCHEMA, pool_batches=3) as w:
        wait_until(lambda: "slowsub" in link.benches(), 5, "alive")
        n = 0
        for _ in range(300 * 20):  # 300 batches, as fast as Python can offer them
            w.offer_telemetry(n * 0.001, ROW)
            if n % 100 == 0:  # events in the same burst must all arrive (BLOCK), in order
                w.offer_event(c.Event(n * 0.001, 0.0, c.EventKind.INFO, c.Severity.INFO,
                                      f"e{n}"))
            n += 1
        assert w.wait_idle(10)

        def marker_arrived() -> bool:  # one more batch until one gets through
            nonlocal n
            if seqs and seqs[-1] > 299:
                return True
            for _ in range(20):
                w.offer_telemetry(n * 0.001, ROW)
                n += 1
            return False

        wait_until(marker_arrived, 10, "a batch after the burst")
        wait_until(lambda: link.benches()["slowsub"].telemetry_received == len(seqs), 5,
                   "counts settled")
        info = link.benches()["slowsub"]
        assert seqs == sorted(seqs) and seqs[0] == 0
        assert info.telemetry_received + info.telemetry_missed == seqs[-1] + 1
        wait_until(lambda: len(events) == 60, 10, "all 60 events")
        assert [e.seq for e in events] == list(range(60))
        assert [e.text for e in events] == [f"e{i}" for i in range(0, 6000, 100)]
        print(f"slow subscriber: received {info.telemetry_received}, missed "
              f"{info.telemetry_missed}, dropped in worker {w.stats.telemetry_dropped}")
