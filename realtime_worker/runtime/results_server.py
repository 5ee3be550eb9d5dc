"""The worker's finished runs, served to the backend over zenoh: manifest and file chunks.

Boundary: reads ``data/runs/<run_id>/`` (never writes); no zenoh import. The transport hands
each query on ``hevbench/{bench}/runs/**`` to :meth:`ResultsServer.answer` on its results
thread and sends back the bytes it returns (see ``contract/results.py`` for the payloads).

A run is served once its run.json holds a terminal state (finished, aborted, fault) and it is
not the run the worker is executing; the files are ``RUN_FILES``. File digests are computed
on the first manifest query of a file and kept while its size and mtime stay the same.
Memory: one chunk (at most ``MAX_CHUNK_BYTES``) per query, the digest in 1 MiB reads.
"""

from __future__ import annotations

import hashlib
import json
import logging
import threading
from collections.abc import Callable
from pathlib import Path

from realtime_worker import contract as c

log = logging.getLogger(__name__)

_TERMINAL = frozenset({c.RunState.FINISHED, c.RunState.ABORTED, c.RunState.FAULT})
_READ_BYTES = 1 << 20


def file_sha256(path: Path) -> str:
    """Hex sha256 of a file, read 1 MiB at a time."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(_READ_BYTES):
            h.update(block)
    return h.hexdigest()


class ResultsServer:
    """``answer(key, payload) -> reply bytes`` for the run keys of one bench; never raises."""

    def __init__(self, bench: str, runs_dir: Path,
                 active_run: Callable[[], str | None] = lambda: None) -> None:
        self.bench = c.validate_bench(bench)
        self.runs_dir = Path(runs_dir)
        self._active_run = active_run
        self._lock = threading.Lock()
        self._digests: dict[Path, tuple[int, int, str]] = {}  # path -> (size, mtime_ns, sha)

    def answer(self, key: str, payload: bytes | None) -> bytes:
        try:
            bench, run_id, name = c.run_query_from_key(key)
            if bench != self.bench:
                return c.results_error(c.ErrorCode.BAD_REQUEST,
                                       f"key {key} is for bench {bench}, not {self.bench}")
            state, reason = self._terminal(run_id)
            if name is None:
                return c.encode_manifest_reply(self.manifest(run_id, state, reason))
            return c.encode_chunk_reply(self.chunk(run_id, name,
                                                   c.decode_chunk_request(payload)))
        except c.ContractError as exc:
            return c.results_error(c.ErrorCode.BAD_REQUEST, str(exc))
        except _Refused as exc:
            return c.results_error(exc.code, str(exc))
        except OSError as exc:
            return c.results_error(c.ErrorCode.UNAVAILABLE, f"{key}: cannot read: {exc}")
        except Exception as exc:  # a bug here must not take the worker's thread down
            log.exception("results query %s failed", key)
            return c.results_error(c.ErrorCode.INTERNAL, f"{type(exc).__name__}: {exc}")

    def _terminal(self, run_id: str) -> tuple[c.RunState, str]:
        """The run's terminal state and reason from its run.json; _Refused otherwise."""
        path = self.runs_dir / run_id / "run.json"
        if run_id == self._active_run():
            raise _Refused(c.ErrorCode.REFUSED, f"run {run_id} is still active on "
                                                f"{self.bench}")
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise _Refused(c.ErrorCode.UNAVAILABLE,
                           f"bench {self.bench} has no run {run_id}") from None
        except ValueError as exc:
            raise _Refused(c.ErrorCode.UNAVAILABLE,
                           f"run {run_id}: run.json unreadable: {exc}") from None
        if not isinstance(data, dict):
            raise _Refused(c.ErrorCode.UNAVAILABLE, f"run {run_id}: run.json holds no object")
        try:
            state = c.RunState(str(data.get("state")))
        except ValueError:
            state = c.RunState.RUNNING
        if state not in _TERMINAL:
            raise _Refused(c.ErrorCode.REFUSED, f"run {run_id} is {state.value} (its run.json "
                                                "holds no terminal state yet)")
        return state, str(data.get("reason") or "")

    def manifest(self, run_id: str, state: c.RunState, reason: str) -> c.RunManifest:
        files, missing = [], {}
        for name in c.RUN_FILES:
            path = self.runs_dir / run_id / name
            if path.is_file():
                size, sha = self._digest(path)
                files.append(c.RunFile(name, size, sha))
            else:
                missing[name] = _why_missing(self.runs_dir / run_id, name)
        return c.RunManifest(run_id, state, reason, tuple(files), missing)

    def _digest(self, path: Path) -> tuple[int, str]:
        st = path.stat()
        with self._lock:
            hit = self._digests.get(path)
        if hit is not None and hit[:2] == (st.st_size, st.st_mtime_ns):
            return hit[0], hit[2]
        sha = file_sha256(path)
        with self._lock:
            self._digests[path] = (st.st_size, st.st_mtime_ns, sha)
        return st.st_size, sha

    def chunk(self, run_id: str, name: str, req: c.ChunkRequest) -> c.Chunk:
        path = self.runs_dir / run_id / name
        if not path.is_file():
            raise _Refused(c.ErrorCode.UNAVAILABLE,
                           f"run {run_id}: {_why_missing(path.parent, name)}")
        size, sha = self._digest(path)
        if req.offset > size:
            raise _Refused(c.ErrorCode.BAD_REQUEST,
                           f"run {run_id} {name}: offset {req.offset} is past its {size} bytes")
        with open(path, "rb") as f:
            f.seek(req.offset)
            data = f.read(min(req.length, size - req.offset))
        return self._chunk(name, req.offset, size, sha, data)

    def _chunk(self, name: str, offset: int, size: int, sha: str, data: bytes) -> c.Chunk:
        return c.Chunk(name, offset, size, sha, data, hashlib.sha256(data).hexdigest())


class _Refused(Exception):
    def __init__(self, code: c.ErrorCode, message: str) -> None:
        super().__init__(message)
        self.code = code


def _why_missing(run_dir: Path, name: str) -> str:
    if name == "recording.mf4" and (run_dir / "journal.bin").is_file():
        return "no recording.mf4: the journal was kept (see run.json recording.journal_kept)"
    if name == "events.json":
        return "no events.json: the run ended without the worker writing its events " \
               "(worker died, or a run from before events were kept)"
    return f"no {name} on the worker"
