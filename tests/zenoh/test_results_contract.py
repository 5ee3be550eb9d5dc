"""The contract of finished-run results (keys, manifest, chunks) and of a cycle sent as content:
round trips, and every malformed message refused with a ContractError naming the problem."""

from __future__ import annotations

import hashlib

import msgpack  # type: ignore[import-untyped]
import pytest

from realtime_worker import contract as c

SHA = hashlib.sha256(b"x").hexdigest()


def test_run_keys_round_trip_and_refuse_bad_parts() -> None:
    assert c.run_manifest_key("b1", "b1-20260101T000000-abc123") == \
        "hevbench/b1/runs/b1-20260101T000000-abc123/manifest"
    key = c.run_file_key("b1", "r.1", "recording.mf4")
    assert key == "hevbench/b1/runs/r.1/files/recording.mf4"
    assert c.run_query_from_key(key) == ("b1", "r.1", "recording.mf4")
    assert c.run_query_from_key(c.run_manifest_key("b1", "r")) == ("b1", "r", None)
    assert c.runs_wildcard("b1") == "hevbench/b1/runs/**"
    for bad, words in ((lambda: c.run_manifest_key("b1", "../etc"), "run id '../etc'"),
                       (lambda: c.run_manifest_key("b1", "a*b"), "run id 'a*b'"),
                       (lambda: c.run_file_key("b1", "r", "journal.bin"), "'journal.bin' is not"),
                       (lambda: c.run_query_from_key("hevbench/b1/runs/r/files/x"), "'x' is not"),
                       (lambda: c.run_query_from_key("hevbench/b1/runs/r"), "is not hevbench")):
        with pytest.raises(c.ContractError, match=words.replace("*", r"\*").replace(".", r"\.")):
            bad()


def test_manifest_and_chunk_round_trip() -> None:
    m = c.RunManifest("r1", c.RunState.ABORTED, "worker shutdown: SIGTERM",
                      (c.RunFile("run.json", 10, SHA), c.RunFile("recording.mf4", 5, SHA)),
                      {"events.json": "no events.json"})
    assert c.decode_manifest_reply(c.encode_manifest_reply(m)) == m
    ch = c.Chunk("recording.mf4", 2, 5, SHA, b"abc", hashlib.sha256(b"abc").hexdigest())
    assert c.decode_chunk_reply(c.encode_chunk_reply(ch)) == ch
    req = c.ChunkRequest(1 << 20, 4096)
    assert c.decode_chunk_request(c.encode_chunk_request(req)) == req
    err = c.decode_chunk_reply(c.results_error(c.ErrorCode.UNAVAILABLE, "no run r1"))
    assert err == c.RpcError(c.ErrorCode.UNAVAILABLE, "no run r1")


def _reply(result: object) -> bytes:
    return msgpack.packb({"v": 1, "ok": True, "result": result}, use_bin_type=True)  # type: ignore[no-any-return]


GOOD_CHUNK = {"name": "recording.mf4", "offset": 0, "size": 3, "sha256": SHA, "data": b"abc",
              "data_sha256": SHA}
GOOD_MANIFEST = {"run_id": "r1", "state": "finished", "reason": "", "files": [],
                 "missing": {}}


@pytest.mark.parametrize(("decode", "payload", "words"), [
    (c.decode_chunk_reply, b"\xc1", "malformed msgpack"),
    (c.decode_chunk_reply, _reply({**GOOD_CHUNK, "data": "abc"}), "chunk.data: expected bytes"),
    (c.decode_chunk_reply, _reply({**GOOD_CHUNK, "sha256": "xyz"}), "not a hex sha256"),
    (c.decode_chunk_reply, _reply({**GOOD_CHUNK, "offset": 2}), "past the file's 3 bytes"),
    (c.decode_chunk_reply, _reply({**GOOD_CHUNK, "name": "../x"}), "chunk.name: '../x'"),
    (c.decode_chunk_reply, _reply({**GOOD_CHUNK, "extra": 1}), r"unknown field\(s\) extra"),
    (c.decode_chunk_reply, _reply({k: v for k, v in GOOD_CHUNK.items() if k != "size"}),
     "missing field 'size'"),
    (c.decode_manifest_reply, _reply({**GOOD_MANIFEST, "state": "sleepy"}),
     "'sleepy' is not one of"),
    (c.decode_manifest_reply, _reply({**GOOD_MANIFEST, "run_id": "a/b"}), "run_id: run id"),
    (c.decode_manifest_reply, _reply({**GOOD_MANIFEST, "files": [{"name": "run.json",
                                                                  "size": -1,
                                                                  "sha256": SHA}]}),
     "files\\[0\\].size: -1 is below 0"),
    (c.decode_manifest_reply, _reply({**GOOD_MANIFEST, "missing": {"x": "why"}}),
     "manifest.missing"),
    (c.decode_chunk_request, b"", "empty"),
    (c.decode_chunk_request, msgpack.packb({"v": 1, "offset": 0, "length": 0}), "length: 0"),
    (c.decode_chunk_request, msgpack.packb({"v": 1, "offset": -1, "length": 1}), "below 0"),
    (c.decode_chunk_request, msgpack.packb({"v": 1, "offset": 0, "length": 1 << 30}),
     "outside"),
])
def test_malformed_results_messages_are_named(decode: object, payload: bytes,
                                              words: str) -> None:
    with pytest.raises(c.ContractError, match=words):
        decode(payload)  # type: ignore[operator]


def test_start_carries_cycle_content_within_a_bound() -> None:
    csv = "time_s,speed_kmh\n" + "".join(f"{t},10\n" for t in range(1, 50_000))
    req = c.make_request("start", {"spec": {"cycle": "mine", "vehicle": "v"}, "cycle_csv": csv})
    data = c.encode_request(req)
    assert len(data) > c.MAX_RPC_BYTES  # larger than any other request
    back = c.decode_request("start", data)
    assert isinstance(back.args, c.StartArgs) and back.args.cycle_csv == csv
    too_big = "x" * (c.MAX_CYCLE_CSV_BYTES + 1)
    with pytest.raises(c.ContractError, match="cycle_csv: more than"):
        c.make_request("start", {"spec": {"cycle": "mine", "vehicle": "v"},
                                 "cycle_csv": too_big})
    with pytest.raises(c.ContractError, match="exceeds"):
        c.decode_request("pause", b"\x00" * (c.MAX_RPC_BYTES + 1))
