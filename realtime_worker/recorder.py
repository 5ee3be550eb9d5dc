"""Lossless 1 kHz recording: a crash-safe append-only journal, finalised to MDF4 (asammdf).

Boundary: the loop calls :meth:`Recorder.push` (one row per step, never blocks, never
drops silently) and :meth:`Recorder.push_event`; a writer thread owns the file. Finalising
and recovery (journal -> MDF4) run after the loop, never in it.

Finalising (:func:`finalise_journal`, also what recovery runs) writes ``recording.mf4``, reads
it back and compares it with the journal (:func:`verify_mdf`); the journal is removed only when
they match and nothing was left out. Otherwise it stays next to the MDF4 and the report's
``journal_kept`` says why; a second conversion can always be made from it.

Journal layout (``data/runs/<run_id>/journal.bin``), all little-endian:
  file header: b"HEVJRNL1", u32 json_len, u32 crc32(json), json (channels, units, dt_s,
               start_wall_s = UTC epoch s when the journal opened, just before row 0,
               run metadata)
  record:      4-byte tag (b"ROWS" or b"EVTS"), u32 payload_len, u64 first_row, u32 count,
               u32 crc32 (over the 20 header bytes before it and the payload), payload
  ROWS payload: count x n_channels float64, row-major; first_row is the step index of the
               first row, so a gap can never pass unnoticed
  EVTS payload: JSON list of [t_s, kind, text]
Each record goes to the kernel with one ``write`` as soon as it is built (no user-space
buffer), so a SIGKILL loses only what is still in the queue; ``fsync`` runs at least every
``fsync_interval_s`` against power loss. A torn last record (short or bad CRC) is dropped by
:func:`read_journal`; everything before it is intact by construction.

Overflow policy: the queue is bounded; when it is full ``push`` returns False, ``overflowed``
turns True and stays True, and no later row is accepted, so the recording stays contiguous
and ends where the loss began. The run must abort (the worker checks ``ok``).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import re
import struct
import threading
import time
import zlib
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, BinaryIO, Protocol
from xml.etree import ElementTree
from xml.sax.saxutils import escape

import numpy as np

EventTuple = tuple[float, str, str]

MAGIC = b"HEVJRNL1"
JOURNAL_NAME = "journal.bin"
MDF_NAME = "recording.mf4"
RUN_JSON_NAME = "run.json"
_REC = struct.Struct("<4sIQII")  # tag, payload_len, first_row, count, crc32
_REC_CRC_OFFSET = 20
TAG_ROWS = b"ROWS"
TAG_EVTS = b"EVTS"
_U32x2 = struct.Struct("<II")
_RUN_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$")
# asammdf save(compression=...): 0 none, 1 deflate, 2 transposed deflate (MDF 4.10 DZ
# blocks, which MDF4 viewers read). Transposed deflate: an NEDC at 1 kHz is 79 MB instead of
# 557 MB for ~1.4x the finalise time (benchmarks/recording_size.py, docs/architecture.md).
MDF_COMPRESSION = 2


class ChannelLike(Protocol):
    @property
    def name(self) -> str: ...

    @property
    def unit(self) -> str: ...


class JournalError(Exception):
    """The journal cannot be read (bad header) or, when strict, is damaged."""


def run_dir_for(runs_root: Path, run_id: str) -> Path:
    if not _RUN_ID.match(run_id):
        raise ValueError(f"invalid run id {run_id!r}: letters, digits, '_', '-', '.' only")
    return Path(runs_root) / run_id


def write_run_json(run_dir: Path, data: Mapping[str, Any], name: str = RUN_JSON_NAME) -> Path:
    """Writes ``run.json`` (or ``name``) atomically (tmp, fsync, rename, fsync of the dir)."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    final = run_dir / name
    tmp = run_dir / f".{name}.tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=2, sort_keys=True, default=str)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, final)
    _fsync_dir(run_dir)
    return final


def _fsync_dir(d: Path) -> None:
    fd = os.open(d, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _record(tag: bytes, first_row: int, count: int, payload: bytes) -> bytes:
    head = _REC.pack(tag, len(payload), first_row, count, 0)[:_REC_CRC_OFFSET]
    crc = zlib.crc32(payload, zlib.crc32(head))
    return head + struct.pack("<I", crc) + payload


def _open_append(path: Path) -> BinaryIO:
    # Unbuffered: every record reaches the kernel in one write, which a SIGKILL cannot undo.
    return open(path, "ab", buffering=0)


@dataclass(slots=True)
class RecorderStats:
    rows_pushed: int = 0
    rows_written: int = 0
    events_written: int = 0
    bytes_written: int = 0
    blocks_written: int = 0
    fsyncs: int = 0
    max_queue: int = 0
    waits: int = 0  # wait_room() calls that had to wait (non-real-time paces only)
    wait_s: float = 0.0


class Recorder:
    """Journal writer. ``start()`` before the loop, ``close()`` after it, then ``finalise()``.

    ``file_factory`` opens the journal for appending; tests inject a slow one.
    """

    def __init__(
        self,
        run_dir: Path,
        channels: Sequence[ChannelLike],
        dt_s: float,
        metadata: Mapping[str, Any] | None = None,
        queue_rows: int = 5000,
        block_rows: int = 50,
        poll_s: float = 0.02,
        fsync_interval_s: float = 0.5,
        file_factory: Callable[[Path], BinaryIO] = _open_append,
    ) -> None:
        names = [c.name for c in channels]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"duplicate channel names: {dup}")
        if not names:
            raise ValueError("a recording needs at least one channel")
        if "time" in names:
            raise ValueError("channel name 'time' is reserved for the MDF4 master channel")
        if not 0 < fsync_interval_s <= 1.0:
            raise ValueError("fsync_interval_s must be in (0, 1] s: at most 1 s may be lost")
        self.run_dir = Path(run_dir)
        self.journal_path = self.run_dir / JOURNAL_NAME
        self.names = names
        self.units = [c.unit for c in channels]
        # a channel's description (if it has one) becomes its MDF4 channel comment, its
        # value_texts ((value, text) pairs of a state channel) a value-to-text conversion
        self.comments = [str(getattr(c, "description", "") or "") for c in channels]
        self.value_texts = [[[int(v), str(t)] for v, t in getattr(c, "value_texts", ())]
                            for c in channels]
        self.n_ch = len(names)
        self.dt_s = dt_s
        self.metadata = dict(metadata or {})
        self.queue_rows = queue_rows
        self.block_rows = block_rows
        self.poll_s = poll_s
        self.fsync_interval_s = fsync_interval_s
        self._file_factory = file_factory
        self._rows: deque[tuple[float, ...]] = deque()
        self._events: deque[EventTuple] = deque()
        self._overflowed = False
        self.fault: str | None = None
        self.stats = RecorderStats()
        self._wake = threading.Event()
        self._stop = False
        # Flush requests are counted, not flagged, so one arriving while the writer fsyncs
        # is never lost: the writer acknowledges the count it had read before the fsync.
        self._flush_requested = 0
        self._flush_done = 0
        self._flushed = threading.Event()
        self._drained = threading.Event()  # set after every writer pass (wait_room)
        self._thread: threading.Thread | None = None
        self._f: BinaryIO | None = None
        self._structs: dict[int, struct.Struct] = {}

    # --- hot path (loop thread) ----------------------------------------------------------

    def push(self, row: tuple[float, ...]) -> bool:
        """Queues one step's row; False (and ``overflowed``) if the queue is full."""
        if self._overflowed:
            return False
        rows = self._rows
        n = len(rows)
        if n >= self.queue_rows:
            self._overflowed = True
            return False
        rows.append(row)
        self.stats.rows_pushed += 1
        if n > self.stats.max_queue:
            self.stats.max_queue = n
        return True

    @property
    def queued(self) -> int:
        """Rows waiting for the writer."""
        return len(self._rows)

    def wait_room(self, max_rows: int, timeout_s: float) -> bool:
        """Back-pressure for paces that are not real time (offline, accelerated): block, GIL
        released, until at most ``max_rows`` rows wait; False if the writer made no room by
        ``timeout_s`` or is gone. A real-time loop never calls this: it aborts on overflow."""
        if len(self._rows) <= max_rows:
            return True
        t0 = time.monotonic()
        deadline = t0 + timeout_s
        ok = True
        while len(self._rows) > max_rows:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or self._thread is None or not self._thread.is_alive():
                ok = False
                break
            self._drained.clear()
            self._wake.set()
            self._drained.wait(min(remaining, 0.01))
        self.stats.waits += 1
        self.stats.wait_s += time.monotonic() - t0
        return ok

    def push_event(self, t_s: float, kind: str, text: str) -> None:
        self._events.append((t_s, kind, text))

    def request_flush(self) -> None:
        """Non-blocking: the writer drains the queue and fsyncs on its next pass."""
        self._flush_requested += 1
        self._wake.set()

    @property
    def overflowed(self) -> bool:
        return self._overflowed

    @property
    def ok(self) -> bool:
        """False once a row was refused or the writer failed: the run must abort."""
        return not self._overflowed and self.fault is None

    # --- lifecycle -----------------------------------------------------------------------

    def start(self) -> None:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if self.journal_path.exists():
            raise FileExistsError(f"{self.journal_path} exists: a run id is used once")
        header = json.dumps({
            "format": "hevbench-journal", "version": 1, "dt_s": self.dt_s,
            "start_wall_s": time.time(),  # the MDF4 header start time (the run's start)
            "channels": [{"name": n, "unit": u, "comment": cm, "value_texts": vt}
                         for n, u, cm, vt in zip(self.names, self.units, self.comments,
                                                 self.value_texts, strict=True)],
            "metadata": self.metadata,
        }, default=str).encode()
        self._f = self._file_factory(self.journal_path)
        self._f.write(MAGIC + _U32x2.pack(len(header), zlib.crc32(header)) + header)
        os.fsync(self._f.fileno())
        _fsync_dir(self.run_dir)
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self._thread.start()

    def wait_flushed(self, timeout_s: float) -> bool:
        """Blocks (outside the loop only) until every flush requested so far is on disk."""
        target = self._flush_requested
        deadline = time.monotonic() + timeout_s
        while self._flush_done < target:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or (self._thread is not None and not self._thread.is_alive()):
                return self._flush_done >= target
            self._flushed.wait(min(remaining, 0.05))
            self._flushed.clear()
        return True

    def close(self, timeout_s: float = 10.0) -> RecorderStats:
        """Drains the queue, fsyncs and closes the journal (call after the loop ended)."""
        self._stop = True
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                self.fault = self.fault or f"writer did not finish within {timeout_s} s"
        return self.stats

    def finalise(self) -> FinaliseReport:
        """Journal -> ``recording.mf4``, verified; the journal goes once the MDF4 matches it
        and holds every row this writer wrote (after :meth:`close`)."""
        return finalise_journal(self.run_dir, expected_rows=self.stats.rows_written)

    # --- writer thread -------------------------------------------------------------------

    def _run(self) -> None:
        f = self._f
        assert f is not None
        last_sync = time.monotonic()
        try:
            while True:
                stopping = self._stop
                self._drain(f)
                self._drained.set()
                now = time.monotonic()
                requested = self._flush_requested
                if (requested != self._flush_done or stopping
                        or now - last_sync >= self.fsync_interval_s):
                    if requested != self._flush_done:
                        self._drain(f)  # rows pushed up to the request are in this fsync
                    os.fsync(f.fileno())
                    self.stats.fsyncs += 1
                    last_sync = now
                    self._flush_done = requested
                    self._flushed.set()
                if stopping and not self._rows and not self._events:
                    break
                self._wake.wait(self.poll_s)
                self._wake.clear()
        except Exception as exc:  # noqa: BLE001 - any writer failure must reach the run
            self.fault = f"recorder writer failed: {type(exc).__name__}: {exc}"
        finally:
            self._flushed.set()
            f.close()

    def _drain(self, f: BinaryIO) -> None:
        rows = self._rows
        events = self._events
        st = self.stats
        while rows:
            k = min(len(rows), self.block_rows)
            chunk = [rows.popleft() for _ in range(k)]
            s = self._structs.get(k)
            if s is None:
                s = self._structs[k] = struct.Struct(f"<{k * self.n_ch}d")
            flat = list(itertools.chain.from_iterable(chunk))
            if len(flat) != k * self.n_ch:
                bad = [len(r) for r in chunk if len(r) != self.n_ch]
                raise ValueError(f"row has {bad[0]} values, expected {self.n_ch}")
            rec = _record(TAG_ROWS, st.rows_written, k, s.pack(*flat))
            f.write(rec)
            st.rows_written += k
            st.bytes_written += len(rec)
            st.blocks_written += 1
        if events:
            evs = [events.popleft() for _ in range(len(events))]
            payload = json.dumps([[t, kd, tx] for t, kd, tx in evs]).encode()
            rec = _record(TAG_EVTS, st.rows_written, len(evs), payload)
            f.write(rec)
            st.events_written += len(evs)
            st.bytes_written += len(rec)


# --- reading, finalising, recovering --------------------------------------------------


@dataclass(slots=True)
class Journal:
    header: dict[str, Any]
    path: Path
    data_offset: int
    valid_end: int = 0  # offset after the last good record
    file_size: int = 0
    torn_reason: str = ""
    events: list[EventTuple] = field(default_factory=list)
    rows: int = 0  # good rows read so far
    first_row: np.ndarray | None = None  # values of row 0 and of the last good row
    last_row: np.ndarray | None = None


def open_journal(path: Path) -> Journal:
    with open(path, "rb") as f:
        head = f.read(16)
        if len(head) < 16 or head[:8] != MAGIC:
            raise JournalError(f"{path}: not a hevbench journal (bad magic)")
        n, crc = _U32x2.unpack(head[8:16])
        js = f.read(n)
        if len(js) != n or zlib.crc32(js) != crc:
            raise JournalError(f"{path}: journal header torn or corrupt")
        size = os.fstat(f.fileno()).st_size
    return Journal(json.loads(js), Path(path), 16 + n, 16 + n, size)


def iter_row_blocks(j: Journal) -> Iterator[np.ndarray]:
    """Yields each ROWS block as an (n, n_ch) float64 array; collects events into ``j``.

    Stops at the first short record, bad CRC or non-contiguous row index and records why
    in ``j.torn_reason``; ``j.valid_end`` is where the good data ends.
    """
    n_ch = len(j.header["channels"])
    expected_row = 0
    with open(j.path, "rb") as f:
        f.seek(j.data_offset)
        pos = j.data_offset
        while True:
            head = f.read(_REC.size)
            if not head:
                break
            if len(head) < _REC.size:
                j.torn_reason = f"short record header at byte {pos}"
                break
            tag, plen, first, count, crc = _REC.unpack(head)
            payload = f.read(plen)
            if len(payload) < plen:
                j.torn_reason = f"short record payload at byte {pos}"
                break
            if zlib.crc32(payload, zlib.crc32(head[:_REC_CRC_OFFSET])) != crc:
                j.torn_reason = f"CRC mismatch at byte {pos}"
                break
            if tag == TAG_ROWS:
                if first != expected_row or plen != count * n_ch * 8:
                    j.torn_reason = (f"row block at byte {pos} starts at row {first}, "
                                     f"expected {expected_row}")
                    break
                expected_row += count
                block = np.frombuffer(payload, dtype="<f8").reshape(count, n_ch)
                if count:
                    if j.first_row is None:
                        j.first_row = block[0].copy()
                    j.last_row = block[-1].copy()
                j.rows = expected_row
                yield block
            elif tag == TAG_EVTS:
                j.events.extend((float(t), str(k), str(x)) for t, k, x in json.loads(payload))
            else:
                j.torn_reason = f"unknown record tag {tag!r} at byte {pos}"
                break
            pos += _REC.size + plen
            j.valid_end = pos


@dataclass(frozen=True, slots=True)
class FinaliseReport:
    mdf_path: Path
    rows: int
    duration_s: float
    events: int
    dropped_bytes: int  # torn tail left out (0 after a clean close)
    torn_reason: str
    seconds: float  # wall time the conversion took
    # why the journal was kept next to the MDF4; "" = removed, the MDF4 matched it
    journal_kept: str = ""
    verify_s: float = 0.0  # wall time of the verification (finalise_journal)


def journal_to_mdf(journal_path: Path, mdf_path: Path, chunk_rows: int = 60_000,
                   compression: int = MDF_COMPRESSION) -> FinaliseReport:
    """Converts a journal (clean or torn) into one MDF4 channel group, written atomically.

    Master channel ``time`` = row index x dt_s (exact, no accumulated float error); every
    channel keeps its unit; state channels get a value-to-text conversion; events become
    MDF4 marker events (name = kind, comment = text); run metadata goes into the header
    comment as JSON. The journal is left as it is (see :func:`finalise_journal`).
    """
    return _convert(open_journal(journal_path), Path(mdf_path), chunk_rows, compression)


def _value_to_text(pairs: Sequence[Sequence[Any]]) -> dict[str, Any] | None:
    """asammdf conversion dict (an MDF4 value-to-text table) for (value, text) pairs; the raw
    value stays what is stored, viewers show the text."""
    if not pairs:
        return None
    conv: dict[str, Any] = {}
    for i, (value, text) in enumerate(pairs):
        conv[f"val_{i}"] = float(value)
        conv[f"text_{i}"] = str(text).encode()
    return conv


def _convert(j: Journal, mdf_path: Path, chunk_rows: int, compression: int) -> FinaliseReport:
    from asammdf import MDF, Signal  # heavy import, kept off the worker's start-up path
    from asammdf.blocks import v4_constants as v4c
    from asammdf.blocks.v4_blocks import EventBlock

    t_start = time.perf_counter()
    names = [c["name"] for c in j.header["channels"]]
    units = [c["unit"] for c in j.header["channels"]]
    # older journals have no comments and no value texts
    comments = [str(c.get("comment", "")) for c in j.header["channels"]]
    convs = [_value_to_text(c.get("value_texts", ())) for c in j.header["channels"]]
    dt_s = float(j.header["dt_s"])
    mdf = MDF(version="4.10")
    rows = 0
    appended = False
    pending: list[np.ndarray] = []
    pending_n = 0

    def flush() -> None:
        nonlocal rows, appended, pending, pending_n
        if not pending:
            return
        block = np.concatenate(pending) if len(pending) > 1 else pending[0]
        t = (rows + np.arange(block.shape[0], dtype=np.float64)) * dt_s
        cols = [np.ascontiguousarray(block[:, i]) for i in range(block.shape[1])]
        if not appended:
            sigs = [Signal(c, t, name=n, unit=u, comment=cm, conversion=cv) for c, n, u, cm, cv
                    in zip(cols, names, units, comments, convs, strict=True)]
            mdf.append(sigs, comment="hevbench run channels")
            appended = True
        else:
            mdf.extend(0, [(t, None)] + [(c, None) for c in cols])
        rows += block.shape[0]
        pending, pending_n = [], 0

    for blk in iter_row_blocks(j):
        pending.append(blk)
        pending_n += blk.shape[0]
        if pending_n >= chunk_rows:
            flush()
    flush()
    if not appended:  # an empty run still yields a readable file with its channels
        empty = np.zeros(0)
        mdf.append([Signal(empty, empty, name=n, unit=u, comment=cm, conversion=cv)
                    for n, u, cm, cv in zip(names, units, comments, convs, strict=True)])
    for t_s, kind, text in j.events:
        ev = EventBlock(event_type=v4c.EVENT_TYPE_MARKER, cause=v4c.EVENT_CAUSE_TOOL,
                        sync_base=round(t_s * 1e9), sync_factor=1e-9)
        ev.name = kind
        ev.comment = text
        mdf.events.append(ev)
    meta = dict(j.header.get("metadata", {}))
    meta.update(dt_s=dt_s, rows=rows, torn_reason=j.torn_reason)
    mdf.header.start_time = datetime.fromtimestamp(_start_wall_s(j, rows * dt_s), UTC)
    mdf.header.comment = (f"<HDcomment><TX>{escape(json.dumps(meta, default=str))}</TX>"
                          "</HDcomment>")
    tmp = mdf_path.with_name(f".{mdf_path.name}.tmp.mf4")
    mdf.save(tmp, overwrite=True, compression=compression)
    mdf.close()
    os.replace(tmp, mdf_path)
    _fsync_dir(mdf_path.parent)
    return FinaliseReport(mdf_path, rows, rows * dt_s, len(j.events),
                          j.file_size - j.valid_end, j.torn_reason,
                          time.perf_counter() - t_start)


def _start_wall_s(j: Journal, duration_s: float) -> float:
    """When row 0 was recorded: the journal header's time, else the run metadata's (journals
    written before start_wall_s existed), else the journal's last write minus its length.
    Never the time of finalising, which is the end of the run or later."""
    for value in (j.header.get("start_wall_s"),
                  j.header.get("metadata", {}).get("started_wall_s")):
        if isinstance(value, (int, float)) and value > 0:
            return float(value)
    return j.path.stat().st_mtime - duration_s


def metadata_from_comment(hd_comment: str) -> dict[str, Any]:
    """Run metadata back from an MDF header comment written by :func:`journal_to_mdf`."""
    tx = ElementTree.fromstring(hd_comment).find("TX")
    if tx is None or not tx.text:
        raise JournalError("MDF header comment holds no run metadata")
    data = json.loads(tx.text)
    if not isinstance(data, dict):
        raise JournalError("MDF header run metadata is not an object")
    return data


def verify_mdf(mdf_path: Path, j: Journal) -> str:
    """What differs between the MDF4 and the journal it was made from ("" = nothing): the
    file opens, holds every journal channel, as many samples as the journal has rows, the
    master's first/last time is row 0's/the last row's, and the first and last sample of
    every channel equal the journal's values (raw values, NaN equal to NaN)."""
    from asammdf import MDF

    names = [c["name"] for c in j.header["channels"]]
    dt_s = float(j.header["dt_s"])
    try:
        with MDF(mdf_path) as mdf:
            missing = [n for n in names if n not in mdf.channels_db]
            if missing:
                return f"MDF4 lacks channels {missing}"
            if len(mdf.groups) != 1:
                return f"MDF4 has {len(mdf.groups)} channel groups, expected 1"
            count = int(mdf.groups[0].channel_group.cycles_nr)
            if count != j.rows:
                return f"MDF4 has {count} samples, the journal {j.rows} rows"
            if j.rows == 0:
                return ""
            assert j.first_row is not None and j.last_row is not None
            # one pass over the data: asammdf reads every fragment even for one record
            sigs = mdf.select(names, raw=True, copy_master=False)  # one shared time array
            for n, sig, first, last in zip(names, sigs, j.first_row, j.last_row, strict=True):
                if len(sig.samples) != j.rows or len(sig.timestamps) != j.rows:
                    return f"MDF4 channel {n} has {len(sig.samples)} samples, expected {j.rows}"
                for at, want in ((0, first), (j.rows - 1, last)):
                    t_want = at * dt_s
                    if sig.timestamps[at] != t_want:
                        return (f"MDF4 time at row {at} is {sig.timestamps[at]!r} s, "
                                f"expected {t_want!r} s")
                    got = float(sig.samples[at])
                    if got != want and not (math.isnan(got) and math.isnan(want)):
                        return (f"MDF4 channel {n} row {at} is {got!r}, the journal's "
                                f"{float(want)!r}")
    except Exception as exc:  # noqa: BLE001 - any failure to read is a failed verification
        return f"MDF4 does not read back: {type(exc).__name__}: {exc}"
    return ""


def finalise_journal(run_dir: Path, expected_rows: int | None = None,
                     compression: int = MDF_COMPRESSION) -> FinaliseReport:
    """Journal -> ``recording.mf4``, then verified (:func:`verify_mdf`); the journal is removed
    only when the MDF4 matches it, no torn tail was left out and (if given) it holds
    ``expected_rows`` rows. Otherwise it stays and ``journal_kept`` says why."""
    run_dir = Path(run_dir)
    journal_path = run_dir / JOURNAL_NAME
    j = open_journal(journal_path)
    rep = _convert(j, run_dir / MDF_NAME, 60_000, compression)
    t0 = time.perf_counter()
    problem = verify_mdf(rep.mdf_path, j)
    if problem:
        kept = f"MDF4 not verified: {problem}"
    elif j.torn_reason:
        kept = f"torn tail of {rep.dropped_bytes} bytes left out of the MDF4 ({j.torn_reason})"
    elif expected_rows is not None and j.rows != expected_rows:
        kept = f"the journal holds {j.rows} rows, the writer wrote {expected_rows}"
    else:
        kept = ""
        journal_path.unlink()
        _fsync_dir(run_dir)
    return replace(rep, journal_kept=kept, verify_s=time.perf_counter() - t0)


def recover(run_dir: Path) -> FinaliseReport:
    """Turns the journal a crashed worker left into ``recording.mf4`` (torn tail dropped; the
    journal stays when anything was dropped or the MDF4 does not verify)."""
    return finalise_journal(run_dir)


def recover_all(runs_root: Path) -> dict[Path, FinaliseReport | str]:
    """What the worker runs at start: every unfinalised journal into MDF4. A journal that
    cannot be read at all is reported (the reason string) and left untouched."""
    out: dict[Path, FinaliseReport | str] = {}
    for d in find_unfinalised(runs_root):
        try:
            out[d] = recover(d)
        except JournalError as exc:
            out[d] = str(exc)
    return out


def find_unfinalised(runs_root: Path) -> list[Path]:
    """Run directories with a journal but no recording: what the next start recovers."""
    root = Path(runs_root)
    if not root.is_dir():
        return []
    return sorted(d for d in root.iterdir()
                  if (d / JOURNAL_NAME).is_file() and not (d / MDF_NAME).exists())
