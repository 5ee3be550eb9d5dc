"""A finished run's results over zenoh: the manifest and the file chunks a worker serves (no I/O).

The backend keeps its own copy of every run; nothing is read from the worker's disk:

- ``hevbench/{bench}/runs/{run_id}/manifest`` (no payload) -> ``RpcReply`` whose result is a
  ``RunManifest``: the run's terminal state and reason, and each file (``RUN_FILES``) with
  its size and sha256, or why the worker does not have it.
- ``hevbench/{bench}/runs/{run_id}/files/{name}`` with a ``ChunkRequest`` (offset, length) ->
  ``RpcReply`` whose result is a ``Chunk``: at most ``MAX_CHUNK_BYTES`` of the file from the
  offset, the chunk's own sha256 (a corrupt chunk is detected before it is written) and the
  file's size and sha256 (a file that changed on the worker restarts the transfer).

Errors travel as ``RpcReply`` errors: ``unavailable`` (the worker has no such run),
``refused`` (the run is still active), ``bad_request`` (a request this module refuses).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Final

from ._codec import VERSION, ContractError, Reader, pack, unpack
from .ids import validate_run_id
from .keys import RUN_FILES
from .payloads import RunState
from .rpc import ErrorCode, RpcError, decode_reply, encode_reply, reply_error, reply_ok

CHUNK_BYTES: Final = 1 << 20  # 1 MiB per query: what either side holds of a file at once
MAX_CHUNK_BYTES: Final = 4 << 20
SHA256_RE: Final = re.compile(r"[0-9a-f]{64}")


@dataclass(frozen=True, slots=True)
class RunFile:
    name: str
    size: int
    sha256: str  # hex digest of the whole file


@dataclass(frozen=True, slots=True)
class RunManifest:
    run_id: str
    state: RunState  # the terminal state the worker wrote into run.json
    reason: str
    files: tuple[RunFile, ...]
    missing: Mapping[str, str] = field(default_factory=dict)  # file name -> why it is absent

    def file(self, name: str) -> RunFile | None:
        return next((f for f in self.files if f.name == name), None)


@dataclass(frozen=True, slots=True)
class ChunkRequest:
    offset: int
    length: int = CHUNK_BYTES


@dataclass(frozen=True, slots=True)
class Chunk:
    name: str
    offset: int
    size: int  # the whole file's size
    sha256: str  # the whole file's digest
    data: bytes
    data_sha256: str  # digest of ``data``, to check before writing it


def _name(r: Reader, key: str) -> str:
    name: str = r.str_(key)
    if name not in RUN_FILES:
        raise ContractError(f"{r.what}.{key}: {name!r} is not one of {', '.join(RUN_FILES)}")
    return name


def _sha(r: Reader, key: str) -> str:
    x: str = r.str_(key)
    if SHA256_RE.fullmatch(x) is None:
        raise ContractError(f"{r.what}.{key}: {x!r:.80} is not a hex sha256 digest")
    return x


def _error(what: str, data: bytes) -> RpcError | Reader:
    rep = decode_reply(data)
    if not rep.ok:
        assert rep.error is not None
        return rep.error
    return Reader(what, rep.result, versioned=False)


def encode_manifest_reply(m: RunManifest) -> bytes:
    return encode_reply(reply_ok({
        "run_id": validate_run_id(m.run_id), "state": m.state.value, "reason": m.reason,
        "files": [{"name": f.name, "size": f.size, "sha256": f.sha256} for f in m.files],
        "missing": dict(m.missing)}))


def decode_manifest_reply(data: bytes) -> RunManifest | RpcError:
    """The manifest, or the worker's error; raises ContractError on a malformed reply."""
    r = _error("run manifest", data)
    if isinstance(r, RpcError):
        return r
    files = []
    for i, item in enumerate(r.list_("files")):
        f = Reader(f"run manifest.files[{i}]", item, versioned=False)
        files.append(RunFile(_name(f, "name"), f.int_("size", 0), _sha(f, "sha256")))
        f.done()
    missing = r.map_("missing")
    for name, why in missing.items():
        if name not in RUN_FILES or not isinstance(why, str):
            raise ContractError(f"run manifest.missing: {name!r}: {why!r:.60} is not a run "
                                "file with a reason")
    run_id = r.str_("run_id")
    try:
        validate_run_id(run_id)
    except ContractError as exc:
        raise ContractError(f"run manifest.run_id: {exc}") from None
    m = RunManifest(run_id, r.enum("state", RunState), r.str_("reason"), tuple(files),
                    dict(missing))
    r.done()
    return m


def encode_chunk_request(req: ChunkRequest) -> bytes:
    check_chunk_request(req)
    return pack("chunk request", {"v": VERSION, "offset": req.offset, "length": req.length})


def check_chunk_request(req: ChunkRequest) -> ChunkRequest:
    if req.offset < 0:
        raise ContractError(f"chunk request.offset: {req.offset} is below 0")
    if not 1 <= req.length <= MAX_CHUNK_BYTES:
        raise ContractError(f"chunk request.length: {req.length} outside [1, {MAX_CHUNK_BYTES}]")
    return req


def decode_chunk_request(data: bytes | None) -> ChunkRequest:
    if not data:
        raise ContractError("chunk request: empty, expected {v, offset, length}")
    r = unpack("chunk request", data)
    req = ChunkRequest(r.int_("offset", 0), r.int_("length", 1))
    r.done()
    return check_chunk_request(req)


def encode_chunk_reply(ch: Chunk) -> bytes:
    return encode_reply(reply_ok({
        "name": ch.name, "offset": ch.offset, "size": ch.size, "sha256": ch.sha256,
        "data": ch.data, "data_sha256": ch.data_sha256}))


def decode_chunk_reply(data: bytes) -> Chunk | RpcError:
    """The chunk, or the worker's error; raises ContractError on a malformed reply (the
    chunk's checksum is the caller's to check: a corrupt chunk is not a contract error)."""
    r = _error("chunk", data)
    if isinstance(r, RpcError):
        return r
    raw = r.raw("data")
    if not isinstance(raw, bytes):
        raise ContractError(f"chunk.data: expected bytes, got {type(raw).__name__}")
    if len(raw) > MAX_CHUNK_BYTES:
        raise ContractError(f"chunk.data: {len(raw)} bytes exceeds {MAX_CHUNK_BYTES}")
    ch = Chunk(_name(r, "name"), r.int_("offset", 0), r.int_("size", 0), _sha(r, "sha256"),
               raw, _sha(r, "data_sha256"))
    r.done()
    if ch.offset + len(ch.data) > ch.size:
        raise ContractError(f"chunk: offset {ch.offset} + {len(ch.data)} bytes is past the "
                            f"file's {ch.size} bytes")
    return ch


def results_error(code: ErrorCode, message: str) -> bytes:
    """An error reply to a manifest or chunk query."""
    return encode_reply(reply_error(code, message))
