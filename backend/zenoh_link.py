"""Backend side of the zenoh contract; the only backend module that imports zenoh.

Boundary: one zenoh session, decoding with ``realtime_worker.contract``, and callbacks. No web,
no storage: the rest of the backend registers callbacks and calls ``call``/``get_schema``/
``get_manifest``/``get_chunk``.

Threads: callbacks run on zenoh's threads, one at a time per subscription but concurrently
across subscriptions (status vs telemetry vs liveliness). They must be quick and thread-safe
(hand off to asyncio with ``loop.call_soon_threadsafe`` or to a bounded queue); a slow callback
stalls that subscription and makes the worker drop telemetry (counted as gaps below). An
exception in a callback is logged (first few with traceback) and counted, never propagated into
zenoh. ``benches()`` and ``stats`` are safe from any thread. ``call`` and ``get_schema`` block
the calling thread for at most ``timeout_s`` (run them in a thread pool from async code).

Trust: a worker's liveliness token is ``hevbench/{bench}/alive/{boot}``; the newest token of a
bench names its alive boot (a restarted worker's new token replaces the old one, whose lease
may outlive it); for ``GONE_GRACE_S`` after a bench's last token went, its boot still counts
(a worker's last status and events may arrive after its token's end, on another path). A
status, event or telemetry batch is passed on only if it carries that boot (``Status.boot``,
``Event.boot``, ``TelemetryBatch.stream_id``) and a fresh ``seq``: for status and telemetry,
above the last one taken from that boot (order matters: an older status would undo a newer
one); for events, one not taken before (the last ``EVENT_SEQ_WINDOW`` seqs are remembered,
anything older is stale). Anything else (no token, another boot, a replayed or
stale message) is dropped, logged (first few) and counted in ``stats`` (``untrusted``,
``replayed``). A bench named only by such messages never appears in ``benches()``. With the
zenoh access control (docs/deployment.md) only the worker's identity may publish these keys;
this check is the layer under it, against replays and stale or forged messages.

Gap counting: per bench and telemetry ``stream_id``, a batch whose ``seq`` skips ahead adds the
skipped count to ``BenchInfo.telemetry_missed`` (batches dropped by the worker, by zenoh's DROP
congestion control, or lost while this process was slow). A new ``stream_id`` (restarted worker)
starts counting afresh.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any, TypeVar

import zenoh

from realtime_worker import contract as c
from realtime_worker.io.zenoh_config import ZenohSettings, build_config

log = logging.getLogger(__name__)

T = TypeVar("T")
EVENT_SEQ_WINDOW = 4096  # event seqs remembered per bench to refuse replays
GONE_GRACE_S = 2.0  # a boot whose token went still counts this long (messages in flight)


@dataclass(frozen=True, slots=True)
class BenchInfo:
    bench: str
    alive: bool
    status: c.Status | None
    last_seen_s: float  # time.monotonic() of the last liveliness change or message
    last_seen_wall_s: float  # time.time() of the same
    telemetry_received: int = 0
    telemetry_missed: int = 0
    boot: str | None = None  # the alive boot: the newest liveliness token's


@dataclass(frozen=True, slots=True)
class LinkStats:
    decode_errors: int
    callback_errors: int
    untrusted: int = 0  # no liveliness token, or another boot than the alive one
    replayed: int = 0  # seq not above the last one taken from the boot (replayed, stale)


class LinkError(RuntimeError):
    """A query that got no usable answer (``get_schema``); ``code`` is TIMEOUT or UNAVAILABLE."""

    def __init__(self, code: c.ErrorCode, message: str) -> None:
        super().__init__(message)
        self.code = code


class ZenohLink:
    def __init__(self, settings: ZenohSettings | None = None) -> None:
        self._settings = settings or ZenohSettings.backend_default()
        self._lock = threading.Lock()
        self._benches: dict[str, BenchInfo] = {}
        self._streams: dict[str, tuple[str, int]] = {}  # bench -> (stream_id, next seq)
        self._boots: dict[str, list[str]] = {}  # bench -> boots with a token, newest last
        self._gone: dict[str, tuple[str, float]] = {}  # bench -> (last boot, when it went)
        self._last_seq: dict[tuple[str, c.Topic], tuple[str, int]] = {}  # -> (boot, seq)
        self._event_seqs: dict[str, tuple[str, deque[int], set[int]]] = {}  # bench -> boot's
        self._cbs: dict[str, list[Callable[..., None]]] = {
            "status": [], "telemetry": [], "event": [], "liveliness": []}
        self._decode_errors = 0
        self._callback_errors = 0
        self._untrusted = 0
        self._replayed = 0
        self._session: Any = None
        self._decls: list[Any] = []

    # ------------------------------------------------------------ lifecycle

    def start(self) -> None:
        if self._session is not None:
            raise RuntimeError("ZenohLink already started")
        self._session = s = zenoh.open(build_config(self._settings))
        self._decls = [
            s.declare_subscriber(c.wildcard(c.Topic.STATUS), self._on_status_sample),
            s.declare_subscriber(c.wildcard(c.Topic.TELEMETRY), self._on_telemetry_sample),
            s.declare_subscriber(c.wildcard(c.Topic.EVENTS), self._on_event_sample),
            # history=True: workers that were alive before we started are reported too.
            s.liveliness().declare_subscriber(c.wildcard(c.Topic.ALIVE), self._on_alive_sample,
                                              history=True),
        ]

    def stop(self) -> None:
        if self._session is None:
            return
        for d in self._decls:
            d.undeclare()
        self._decls.clear()
        self._session.close()
        self._session = None

    def __enter__(self) -> ZenohLink:
        self.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------ callbacks

    def on_status(self, cb: Callable[[str, c.Status], None]) -> None:
        self._cbs["status"].append(cb)

    def on_telemetry(self, cb: Callable[[str, c.TelemetryBatch], None]) -> None:
        self._cbs["telemetry"].append(cb)

    def on_event(self, cb: Callable[[str, c.Event], None]) -> None:
        self._cbs["event"].append(cb)

    def on_liveliness(self, cb: Callable[[str, bool], None]) -> None:
        self._cbs["liveliness"].append(cb)

    # ------------------------------------------------------------ state

    def benches(self) -> dict[str, BenchInfo]:
        with self._lock:
            return dict(self._benches)

    @property
    def stats(self) -> LinkStats:
        return LinkStats(self._decode_errors, self._callback_errors, self._untrusted,
                         self._replayed)

    # ------------------------------------------------------------ queries

    def call(self, bench: str, method: c.RpcMethod | str,
             payload: Mapping[str, Any] | None = None, timeout_s: float = 2.0,
             caller: str | None = None) -> c.RpcReply:
        """Run ``method`` on ``bench`` with args ``payload``. Never raises for bad input or a
        missing worker: returns an error reply (bad_request / unknown_method are decided
        locally, unavailable / timeout when no worker answers within ``timeout_s``)."""
        try:
            m = c.parse_method(method)
        except c.ContractError as exc:
            return c.reply_error(c.ErrorCode.UNKNOWN_METHOD, str(exc))
        try:
            req = c.make_request(m, payload, caller)
        except c.ContractError as exc:
            return c.reply_error(c.ErrorCode.BAD_REQUEST, str(exc))
        return self.call_raw(bench, req.method.value, c.encode_request(req), timeout_s)

    def call_raw(self, bench: str, method: str, payload: bytes,
                 timeout_s: float = 2.0) -> c.RpcReply:
        """Send ``payload`` unchecked to ``hevbench/{bench}/rpc/{method}`` (diagnostics and
        tests of the worker's own validation)."""
        try:
            key = c.raw_rpc_key(bench, method)
        except c.ContractError as exc:
            return c.reply_error(c.ErrorCode.BAD_REQUEST, str(exc))
        try:
            return self._query(key, payload, timeout_s, c.decode_reply)
        except LinkError as exc:
            return c.reply_error(exc.code, str(exc))
        except c.ContractError as exc:
            return c.reply_error(c.ErrorCode.INTERNAL, f"bad reply from {bench}: {exc}")

    def get_schema(self, bench: str, timeout_s: float = 2.0) -> c.Schema:
        """The bench's schema; raises LinkError (no answer) or ContractError (bad answer)."""
        return self._query(c.schema_key(bench), None, timeout_s, c.decode_schema)

    def get_manifest(self, bench: str, run_id: str,
                     timeout_s: float = 10.0) -> c.RunManifest | c.RpcError:
        """A finished run's manifest, or the worker's error (e.g. the run is still active);
        raises LinkError (no answer) or ContractError (bad answer)."""
        return self._query(c.run_manifest_key(bench, run_id), None, timeout_s,
                           c.decode_manifest_reply)

    def get_chunk(self, bench: str, run_id: str, name: str, offset: int, length: int,
                  timeout_s: float = 10.0) -> c.Chunk | c.RpcError:
        """One chunk of a finished run's file; raises LinkError or ContractError."""
        return self._query(c.run_file_key(bench, run_id, name),
                           c.encode_chunk_request(c.ChunkRequest(offset, length)), timeout_s,
                           c.decode_chunk_reply)

    def _query(self, key: str, payload: bytes | None, timeout_s: float,
               decode: Callable[[bytes], T]) -> T:
        if self._session is None:
            raise LinkError(c.ErrorCode.UNAVAILABLE, "ZenohLink is not started")
        # Replies inherit the query's QoS: BLOCK so a reply is never dropped under load.
        replies = self._session.get(
            key, payload=payload, timeout=timeout_s, target=zenoh.QueryTarget.ALL,
            consolidation=zenoh.ConsolidationMode.NONE,
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.INTERACTIVE_HIGH)
        errors = []
        for reply in replies:  # ends when every queryable has finished, or at the timeout
            if reply.ok is not None:
                return decode(reply.ok.payload.to_bytes())
            errors.append(reply.err.payload.to_string() if reply.err is not None else "?")
        if any("timeout" in e.lower() for e in errors):
            raise LinkError(c.ErrorCode.TIMEOUT,
                            f"{key}: timeout after {timeout_s} s without a reply")
        if errors:
            raise LinkError(c.ErrorCode.UNAVAILABLE, f"{key}: error replies: {'; '.join(errors)}")
        raise LinkError(c.ErrorCode.UNAVAILABLE,
                        f"{key}: no worker answered (nothing serves this key)")

    # ------------------------------------------------------------ zenoh callbacks

    def _decode(self, sample: zenoh.Sample, topic: c.Topic,
                decode: Callable[[bytes], T]) -> tuple[str, T] | None:
        try:
            bench = c.bench_from_key(str(sample.key_expr), topic)
            return bench, decode(sample.payload.to_bytes())
        except c.ContractError as exc:
            self._decode_errors += 1
            if self._decode_errors <= 5:
                log.warning("dropping bad %s sample on %s: %s", topic.value, sample.key_expr, exc)
            return None

    def _touch(self, bench: str, **changes: Any) -> BenchInfo:
        """Update a bench's info under the lock; returns the new info."""
        now, wall = time.monotonic(), time.time()
        old = self._benches.get(bench) or BenchInfo(bench, False, None, now, wall)
        info = replace(old, last_seen_s=now, last_seen_wall_s=wall, **changes)
        self._benches[bench] = info
        return info

    def _dispatch(self, kind: str, *args: Any) -> None:
        for cb in list(self._cbs[kind]):
            try:
                cb(*args)
            except Exception:  # a consumer's bug must not kill zenoh's thread; logged, counted
                self._callback_errors += 1
                if self._callback_errors <= 5:
                    log.exception("%s callback failed", kind)

    def _on_alive_sample(self, sample: zenoh.Sample) -> None:
        try:
            bench, boot = c.alive_from_key(str(sample.key_expr))
        except c.ContractError as exc:
            self._decode_errors += 1
            log.warning("ignoring liveliness token %s: %s", sample.key_expr, exc)
            return
        with self._lock:
            boots = self._boots.setdefault(bench, [])
            if boot in boots:
                boots.remove(boot)
            if sample.kind == zenoh.SampleKind.PUT:
                boots.append(boot)
            elif not boots:
                self._gone[bench] = (boot, time.monotonic())
            alive = bool(boots)
            self._touch(bench, alive=alive, boot=boots[-1] if boots else None)
        log.info("bench %s: token of boot %s %s", bench, boot,
                 "declared" if sample.kind == zenoh.SampleKind.PUT else "gone")
        self._dispatch("liveliness", bench, alive)

    def _trusted(self, bench: str, topic: c.Topic, boot: str, seq: int) -> bool:
        """Whether a message of ``topic`` from ``boot`` with ``seq`` is the alive boot's next
        (see Trust above); called under the lock, records ``seq`` when it is."""
        boots = self._boots.get(bench)
        gone = self._gone.get(bench)
        if boots:
            ok = boots[-1] == boot
        else:
            ok = gone is not None and gone[0] == boot and \
                time.monotonic() - gone[1] < GONE_GRACE_S
        if not ok:
            self._untrusted += 1
            if self._untrusted <= 5:
                log.warning("dropping %s on %s from boot %r: the alive boot is %s",
                            topic.value, bench, boot, boots[-1] if boots else "none (no token)")
            return False
        if topic is c.Topic.EVENTS:
            fresh = self._fresh_event(bench, boot, seq)
        else:
            last = self._last_seq.get((bench, topic))
            fresh = last is None or last[0] != boot or seq > last[1]
            if fresh:
                self._last_seq[(bench, topic)] = (boot, seq)
        if not fresh:
            self._replayed += 1
            if self._replayed <= 5:
                log.warning("dropping %s on %s: seq %d of boot %s taken before or stale "
                            "(replayed)", topic.value, bench, seq, boot)
        return fresh

    def _fresh_event(self, bench: str, boot: str, seq: int) -> bool:
        known = self._event_seqs.get(bench)
        if known is None or known[0] != boot:
            known = self._event_seqs[bench] = (boot, deque(), set())
        _, order, seen = known
        if seq in seen or (len(order) == EVENT_SEQ_WINDOW and seq < min(order)):
            return False
        if len(order) == EVENT_SEQ_WINDOW:
            seen.discard(order.popleft())
        order.append(seq)
        seen.add(seq)
        return True

    def _on_status_sample(self, sample: zenoh.Sample) -> None:
        got = self._decode(sample, c.Topic.STATUS, c.decode_status)
        if got is None:
            return
        bench, status = got
        with self._lock:
            if not self._trusted(bench, c.Topic.STATUS, status.boot, status.seq):
                return
            self._touch(bench, status=status)
        self._dispatch("status", bench, status)

    def _on_telemetry_sample(self, sample: zenoh.Sample) -> None:
        got = self._decode(sample, c.Topic.TELEMETRY, c.decode_telemetry)
        if got is None:
            return
        bench, batch = got
        with self._lock:
            if not self._trusted(bench, c.Topic.TELEMETRY, batch.stream_id, batch.seq):
                return
            stream, nxt = self._streams.get(bench, (batch.stream_id, batch.seq))
            missed = batch.seq - nxt if stream == batch.stream_id and batch.seq > nxt else 0
            old = self._benches.get(bench)
            self._touch(bench,
                        telemetry_received=(old.telemetry_received if old else 0) + 1,
                        telemetry_missed=(old.telemetry_missed if old else 0) + missed)
            if stream != batch.stream_id or batch.seq >= nxt:
                self._streams[bench] = (batch.stream_id, batch.seq + 1)
        self._dispatch("telemetry", bench, batch)

    def _on_event_sample(self, sample: zenoh.Sample) -> None:
        got = self._decode(sample, c.Topic.EVENTS, c.decode_event)
        if got is None:
            return
        bench, event = got
        with self._lock:
            if not self._trusted(bench, c.Topic.EVENTS, event.boot, event.seq):
                return
            self._touch(bench)
        self._dispatch("event", bench, event)
