"""The backend's own copy of every finished run, fetched from its worker over zenoh.

Boundary: writes only under ``data/runs/<run_id>/``; talks to workers through the
``BenchLink`` (``get_manifest``, ``get_chunk``; payloads in ``contract/results.py``). Backend and
worker share no disk: History, KPIs, downloads, replay and comparison read this copy.

When: a run that reaches a terminal state is fetched at once; when a bench comes alive
(liveliness), every ended run of it whose copy is not complete is fetched again (the backend
was away, restarted, or the link dropped mid-transfer). One thread fetches one file at a time,
in the order run.json (KPIs), events.json, recording.mf4.

How: chunks of ``chunk_bytes`` by offset, each checked against its own sha256 before it is
written (a corrupt chunk is asked again, up to ``CHUNK_TRIES`` times), appended to
``<name>.part``; every ``SAVE_EVERY_S`` the part is fsynced and its length recorded as the
verified offset in ``transfer.json``. A transfer resumes from the verified offset (the part is
cut back to it: bytes written after the last record are not trusted); at the end the whole
file's sha256 must equal the worker's, then the part is renamed into place. A file already in
place with the worker's size and sha256 (same machine, same data dir) is not copied.
Memory: one chunk at a time on either side.

``transfer.json`` per file: ``state`` (pending | fetching | complete | failed | absent),
``size``, ``sha256``, ``verified`` (bytes), ``resumed_from``, ``corrupt_chunks``, ``reason``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import queue
import shutil
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from backend.link import BenchLink
from backend.repos import Repo
from realtime_worker import contract as c

log = logging.getLogger(__name__)

TRANSFER_NAME = "transfer.json"
SAVE_EVERY_S = 0.5
CHUNK_TRIES = 3
_READ_BYTES = 1 << 20
# What the console calls each file
LABELS = {"run.json": "summary", "events.json": "events", "recording.mf4": "recording"}

FileCopied = Callable[[str, str, str], None]  # (bench, run_id, file name)


class _Stop(Exception):
    """The backend is stopping: the transfer ends here and resumes next time."""


class _Gone(Exception):
    """The run was deleted from the history while it was being copied."""


def file_sha256(path: Path, limit: int | None = None) -> hashlib._Hash:
    """sha256 of a file (or its first ``limit`` bytes), read 1 MiB at a time."""
    h = hashlib.sha256()
    left = limit
    with open(path, "rb") as f:
        while left is None or left > 0:
            block = f.read(_READ_BYTES if left is None else min(_READ_BYTES, left))
            if not block:
                break
            h.update(block)
            if left is not None:
                left -= len(block)
    return h


def read_transfer(run_dir: Path) -> dict[str, Any]:
    """The copy's state per file ({} when the backend never fetched this run)."""
    try:
        data = json.loads((run_dir / TRANSFER_NAME).read_text())
    except (OSError, ValueError):
        return {}
    files = data.get("files") if isinstance(data, dict) else None
    return files if isinstance(files, dict) else {}


def describe(name: str, st: dict[str, Any], fetching: bool = True) -> str:
    """One line for the console: 'recording: fetching 40 %', '... not fetched: why'.
    ``fetching`` False: no transfer of this run runs now (a record left by a killed backend
    says 'fetching'; it is shown as interrupted)."""
    label = LABELS.get(name, name)
    state, reason = st.get("state"), st.get("reason") or "not fetched yet"
    size = st.get("size") or 0
    pct = 100.0 * (st.get("verified") or 0) / size if size else 0.0
    if state == "fetching" and not fetching:
        state, reason = "pending", f"interrupted at {pct:.0f} % of {_size(size)}"
    if state == "complete":
        return f"{label}: copied ({_size(st.get('size'))})"
    if state == "fetching":
        return f"{label}: fetching {pct:.0f} % of {_size(size)}"
    if state == "absent":
        return f"{label}: not on the worker: {reason}"
    return f"{label}: on the worker, not fetched: {reason}"


def _size(n: object) -> str:
    if not isinstance(n, int):
        return "? bytes"
    return f"{n / 1e6:.1f} MB" if n >= 100_000 else f"{n} bytes"


class RunCopies:
    def __init__(self, link: BenchLink, repo: Repo, runs_dir: Path, *,
                 chunk_bytes: int = c.CHUNK_BYTES, timeout_s: float = 10.0,
                 max_bytes_s: float = 0.0) -> None:
        if not 1 <= chunk_bytes <= c.MAX_CHUNK_BYTES:
            raise ValueError(f"chunk_bytes {chunk_bytes} outside [1, {c.MAX_CHUNK_BYTES}]")
        self.link = link
        self.repo = repo
        self.runs_dir = runs_dir
        self.chunk_bytes = chunk_bytes
        self.timeout_s = timeout_s
        self.max_bytes_s = max_bytes_s  # 0: as fast as the link goes
        self._queue: queue.Queue[tuple[str, str | None]] = queue.Queue()  # None: a bench
        self._queued: set[str] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._sinks: list[FileCopied] = []
        self.current: str | None = None  # the run being fetched now

    def on_copied(self, sink: FileCopied) -> None:
        self._sinks.append(sink)

    # lifecycle --------------------------------------------------------------------------
    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._main, name="run-copies", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.timeout_s + 2.0)

    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # requests (any thread) --------------------------------------------------------------
    def want(self, bench: str, run_id: str) -> None:
        """Fetch this run (again) soon; a run already waiting is not queued twice."""
        with self._lock:
            if run_id in self._queued:
                return
            self._queued.add(run_id)
        self._queue.put((bench, run_id))

    def want_bench(self, bench: str) -> None:
        """Every ended run of ``bench`` whose copy is not complete (the bench came alive);
        the runs are looked up on the copier's thread, not the caller's (a zenoh callback)."""
        self._queue.put((bench, None))

    def _queue_bench(self, bench: str) -> None:
        _, runs = self.repo.list_runs(bench=bench, status=None, cycle=None, limit=1_000_000,
                                      offset=0)
        for run in reversed(runs):  # oldest first
            if not run.status.is_active and not self.complete(run.id):
                self.want(bench, run.id)

    def complete(self, run_id: str) -> bool:
        """Every file copied, or known to be absent on the worker."""
        files = read_transfer(self.runs_dir / run_id)
        return bool(files) and all(st.get("state") in ("complete", "absent")
                                   for st in files.values())

    # the fetching thread ----------------------------------------------------------------
    def _main(self) -> None:
        while not self._stop.is_set():
            try:
                bench, run_id = self._queue.get(timeout=0.2)
            except queue.Empty:
                continue
            if run_id is None:
                try:
                    self._queue_bench(bench)
                except Exception:
                    log.exception("could not list the runs of %s to copy", bench)
                continue
            with self._lock:
                self._queued.discard(run_id)
            self.current = run_id
            try:
                self.fetch(bench, run_id)
            except _Stop:
                return
            except Exception:  # a bug must not end the copies of every later run
                log.exception("copy of run %s failed", run_id)
            finally:
                self.current = None

    def fetch(self, bench: str, run_id: str) -> None:
        """Bring the copy of one run up to date with its worker (blocking)."""
        run_dir = self.runs_dir / c.validate_run_id(run_id)
        try:
            self._fetch(bench, run_id, run_dir)
        except _Gone:
            shutil.rmtree(run_dir, ignore_errors=True)

    def _fetch(self, bench: str, run_id: str, run_dir: Path) -> None:
        files = read_transfer(run_dir)
        try:
            m = self.link.get_manifest(bench, run_id, self.timeout_s)
        except c.ContractError as exc:
            self._all_pending(run_dir, files, f"bad answer from worker {bench}: {exc}")
            return
        except Exception as exc:  # LinkError: no answer
            self._all_pending(run_dir, files, f"worker {bench} not reached: {exc}")
            return
        if isinstance(m, c.RpcError):
            state = "absent" if m.code is c.ErrorCode.UNAVAILABLE else "pending"
            self._all_pending(run_dir, files, m.message, state)
            return
        for name in c.RUN_FILES:
            f = m.file(name)
            if f is None:
                files[name] = {"state": "absent", "reason": m.missing.get(name, "not sent")}
                self._save(run_dir, files)
                continue
            if self._copy_file(bench, run_id, run_dir, f, files):
                for sink in self._sinks:
                    try:
                        sink(bench, run_id, name)
                    except Exception:
                        log.exception("after copying %s of %s", name, run_id)

    def _all_pending(self, run_dir: Path, files: dict[str, Any], why: str,
                     state: str = "pending") -> None:
        for name in c.RUN_FILES:
            st = files.get(name, {})
            if st.get("state") != "complete":
                files[name] = {**st, "state": state, "reason": why}
        self._save(run_dir, files)

    def _copy_file(self, bench: str, run_id: str, run_dir: Path, f: c.RunFile,
                   files: dict[str, Any]) -> bool:
        """True when the file became complete now (False: already was, or failed)."""
        final, part = run_dir / f.name, run_dir / f"{f.name}.part"
        st = files.get(f.name, {})
        if (st.get("state") == "complete" and st.get("sha256") == f.sha256
                and final.is_file() and final.stat().st_size == f.size):
            return False
        run_dir.mkdir(parents=True, exist_ok=True)
        if final.is_file() and final.stat().st_size == f.size and \
                file_sha256(final).hexdigest() == f.sha256:
            files[f.name] = {"state": "complete", "size": f.size, "sha256": f.sha256,
                             "verified": f.size, "resumed_from": None, "corrupt_chunks": 0,
                             "reason": None}
            self._save(run_dir, files)
            return True
        same = st.get("sha256") == f.sha256 and part.is_file()
        verified = int(st.get("verified") or 0) if same else 0
        if verified > (part.stat().st_size if part.is_file() else 0):
            verified = 0  # the record claims more than the part holds: start again
        st = {"state": "fetching", "size": f.size, "sha256": f.sha256, "verified": verified,
              "resumed_from": verified, "corrupt_chunks": int(st.get("corrupt_chunks") or 0)
              if same else 0, "reason": None}
        files[f.name] = st
        self._save(run_dir, files)
        h = file_sha256(part, verified) if verified else hashlib.sha256()
        try:
            with open(part, "r+b" if part.is_file() else "wb") as out:
                out.truncate(verified)
                out.seek(verified)
                try:
                    self._transfer(bench, run_id, run_dir, f, files, st, out, h)
                finally:  # every chunk written was checked: on disk, it counts as verified
                    out.flush()
                    os.fsync(out.fileno())
        except _Transfer as exc:
            st.update(state="failed", reason=str(exc))
            self._save(run_dir, files)
            return False
        except _Stop:
            st.update(state="pending", reason="interrupted: the backend stopped; resumes "
                      "when the bench is next seen alive")
            self._save(run_dir, files)
            raise
        if h.hexdigest() != f.sha256:
            part.unlink(missing_ok=True)
            st.update(state="failed", verified=0, reason=(
                f"sha256 of the copy {h.hexdigest()[:12]}... differs from the worker's "
                f"{f.sha256[:12]}...; fetched again next time"))
            self._save(run_dir, files)
            return False
        os.replace(part, final)
        st.update(state="complete", verified=f.size, reason=None)
        self._save(run_dir, files)
        return True

    def _transfer(self, bench: str, run_id: str, run_dir: Path, f: c.RunFile,
                  files: dict[str, Any], st: dict[str, Any], out: Any, h: Any) -> None:
        """Chunks from ``st['verified']`` to the end of the file, appended to ``out``."""
        offset = int(st["verified"])
        saved = time.monotonic()
        t0, sent = time.monotonic(), 0
        tries = 0
        while offset < f.size:
            if self._stop.is_set():
                raise _Stop
            if self.max_bytes_s > 0:  # stay under the configured bandwidth
                ahead = sent / self.max_bytes_s - (time.monotonic() - t0)
                if ahead > 0 and self._stop.wait(ahead):
                    raise _Stop
            try:
                ch = self.link.get_chunk(bench, run_id, f.name, offset, self.chunk_bytes,
                                         self.timeout_s)
            except Exception as exc:  # LinkError, ContractError
                raise _Transfer(f"interrupted at {offset} of {f.size} bytes: {exc}") from None
            if isinstance(ch, c.RpcError):
                raise _Transfer(f"the worker refused the chunk at {offset}: {ch.message}")
            if (ch.size, ch.sha256) != (f.size, f.sha256):
                raise _Transfer("the file changed on the worker during the transfer; "
                                "fetched again next time")
            if ch.offset != offset or not ch.data:
                raise _Transfer(f"asked offset {offset}, got {len(ch.data)} bytes at "
                                f"{ch.offset}")
            if hashlib.sha256(ch.data).hexdigest() != ch.data_sha256:
                st["corrupt_chunks"] = int(st.get("corrupt_chunks") or 0) + 1
                tries += 1
                log.warning("run %s %s: corrupt chunk at offset %d (sha256 mismatch), "
                            "try %d of %d", run_id, f.name, offset, tries, CHUNK_TRIES)
                if tries >= CHUNK_TRIES:
                    raise _Transfer(f"corrupt chunk at offset {offset} (sha256 mismatch) "
                                    f"{tries} times")
                continue
            tries = 0
            out.write(ch.data)
            h.update(ch.data)
            offset += len(ch.data)
            sent += len(ch.data)
            st["verified"] = offset
            if time.monotonic() - saved >= SAVE_EVERY_S:
                out.flush()
                os.fsync(out.fileno())  # on disk before the record says it is verified
                self._save(run_dir, files)
                saved = time.monotonic()

    def _save(self, run_dir: Path, files: dict[str, Any]) -> None:
        if self.repo.get_run(run_dir.name) is None:
            raise _Gone
        run_dir.mkdir(parents=True, exist_ok=True)
        tmp = run_dir / f".{TRANSFER_NAME}.tmp"
        tmp.write_text(json.dumps({"files": files}, indent=1))
        os.replace(tmp, run_dir / TRANSFER_NAME)


class _Transfer(Exception):
    """This file's transfer ended early; the message says why (kept as its reason)."""
