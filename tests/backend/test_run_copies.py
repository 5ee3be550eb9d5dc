"""The backend's copy of a finished run against a misbehaving peer, over real zenoh on loopback:
a corrupt chunk is detected by its sha256 and asked again (corrupt every time: the copy fails,
naming the offset, and resumes from the verified offset later); a link that stops answering
mid-transfer leaves the copy at its verified offset, resumed from there; a malformed reply is a
clear reason, and nothing dies. The peer is the worker's own ``ResultsServer`` on a zenoh
session of this process, serving a run folder the backend does not share."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import signal
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import zenoh
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.repos import Run, RunStatus
from backend.run_copies import read_transfer
from backend.settings import Settings
from backend.zenoh_identity import credentials_dir
from realtime_worker import contract as c
from realtime_worker.io import zenoh_auth
from realtime_worker.io.zenoh_config import ZenohSettings, build_config
from realtime_worker.runtime.results_server import ResultsServer
from tests.backend.conftest import REPO, Backend, make_settings
from tests.helpers import free_port, stop_processes, wait_for

pytestmark = pytest.mark.timeout(120)
BENCH = "flaky"
CHUNK = 64 * 1024
SIZE = 20 * CHUNK + 123  # the last chunk is a short one
Tamper = Callable[[str, int, bytes], bytes | None]  # (file name, offset, reply) -> reply|None


def _worker_run(root: Path, run_id: str) -> bytes:
    folder = root / "runs" / run_id
    folder.mkdir(parents=True)
    (folder / "run.json").write_text(json.dumps({
        "run_id": run_id, "state": "finished", "reason": "end of cycle",
        "results": {"fuel_kg": 0.125, "completion_pct": 100.0}}))
    (folder / "events.json").write_text(json.dumps({"events": [
        {"t_s": 0.0, "wall_time_s": 1.0, "kind": "transition", "severity": "info",
         "text": "armed -> running", "data": {}},
        {"t_s": 1.5, "wall_time_s": 2.0, "kind": "alarm", "severity": "warning",
         "text": "soc low", "data": {"name": "soc"}}], "dropped": 0}))
    data = os.urandom(SIZE)
    (folder / "recording.mf4").write_bytes(data)
    return data


class Peer:
    """Answers run queries of bench ``flaky`` with the worker's ResultsServer; ``tamper`` may
    change a chunk reply or drop it (None: no answer, as if the link went down)."""

    def __init__(self, zport: int | None, root: Path, identity: Path,
                 alive: bool = False) -> None:
        """``zport``: the backend's zenoh port to connect to (None: only listen, on
        ``listen``); ``identity``: the bench's worker identity folder; ``alive``: declare
        the bench's liveliness token, as a worker does."""
        self.server = ResultsServer(BENCH, root / "runs")
        self.tamper: Tamper | None = None
        self.manifest_reply: bytes | None = None  # replaces the manifest answer when set
        self.listen = f"tcp/127.0.0.1:{free_port()}"
        connect = (f"tcp/127.0.0.1:{zport}",) if zport is not None else ()
        self.session = zenoh.open(build_config(ZenohSettings(
            connect=connect, listen=(self.listen,), **zenoh_auth.identity_settings(identity))))
        self.q = self.session.declare_queryable(c.runs_wildcard(BENCH), self._on)
        token_key = c.alive_key(BENCH, c.new_boot_id())
        self.token = self.session.liveliness().declare_token(token_key) if alive else None

    def _on(self, query: Any) -> None:
        key = str(query.key_expr)
        payload = query.payload.to_bytes() if query.payload is not None else None
        reply = self.server.answer(key, payload)
        _, _, name = c.run_query_from_key(key)
        if name is None and self.manifest_reply is not None:
            reply = self.manifest_reply
        elif name is not None and self.tamper is not None:
            tampered = self.tamper(name, c.decode_chunk_request(payload).offset, reply)
            if tampered is None:
                return
            reply = tampered
        query.reply(key, reply)

    def close(self) -> None:
        if self.token is not None:
            self.token.undeclare()
        self.q.undeclare()
        self.session.close()


def _flip(reply: bytes) -> bytes:
    """The same chunk with one byte changed, its digest kept: corruption on the way."""
    ch = c.decode_chunk_reply(reply)
    assert isinstance(ch, c.Chunk)
    data = bytearray(ch.data)
    data[7] ^= 0x5A
    return c.encode_chunk_reply(dataclasses.replace(ch, data=bytes(data)))


def _add_run(svc: Any, run_id: str) -> None:
    now = 1.7e9
    spec = c.RunSpec(cycle="nedc", vehicle="golf_gte_p2", pace=c.Pace.OFFLINE)
    svc.repo.add_run(Run(id=run_id, bench=BENCH, spec=spec, status=RunStatus.finished,
                         status_reason=None, started_by="otto", started_at=now,
                         ended_at=now + 1, results=None, recording_path=None))


def test_corrupt_chunks_dropped_link_and_bad_replies(tmp_path: Path) -> None:
    zport = free_port()
    settings = make_settings(tmp_path / "backend", zport, transfer_chunk_bytes=CHUNK,
                             transfer_timeout_s=1.0)
    root = tmp_path / "worker"
    peer = None
    with TestClient(create_app(settings)) as client:
        b = Backend(client, settings, zport)
        svc = client.app.state.services  # type: ignore[attr-defined]
        peer = Peer(zport, root, b.worker_identity(BENCH))  # type: ignore[arg-type]
        try:
            runs = {name: _worker_run(root, name) for name in ("r-bad", "r-once", "r-drop")}
            for run_id in runs:
                _add_run(svc, run_id)
            sha = {k: hashlib.sha256(v).hexdigest() for k, v in runs.items()}

            def detail(run_id: str) -> dict[str, Any]:
                d: dict[str, Any] = client.get(f"/api/runs/{run_id}", headers=b.viewer).json()
                return d

            # the link must be up before the first query
            wait_for(lambda: isinstance(svc.link.get_manifest(BENCH, "r-bad", 1.0),
                                        c.RunManifest), 10.0, "peer answers")

            # a malformed manifest: a reason, no copy, the copier keeps going
            peer.manifest_reply = b"\x93garbage"
            svc.copies.fetch(BENCH, "r-bad")
            rec = detail("r-bad")["files"]["recording.mf4"]
            assert rec["state"] == "pending" and "malformed msgpack" in rec["reason"], rec
            assert rec["text"].startswith("recording: on the worker, not fetched: bad answer "
                                          "from worker flaky: rpc reply: malformed msgpack")
            peer.manifest_reply = None

            # a chunk corrupt every time it is sent: detected, the copy fails naming it
            at = 3 * CHUNK
            peer.tamper = lambda name, off, rep: _flip(rep) if (name, off) == (
                "recording.mf4", at) else rep
            svc.copies.fetch(BENCH, "r-bad")
            d = detail("r-bad")
            rec = d["files"]["recording.mf4"]
            assert rec["state"] == "failed" and not d["has_recording"], rec
            assert f"corrupt chunk at offset {at} (sha256 mismatch) 3 times" in rec["reason"]
            assert rec["text"] == f"recording: on the worker, not fetched: {rec['reason']}"
            assert rec["verified"] == at
            assert client.get("/api/runs/r-bad/recording.mf4",
                              headers=b.viewer).status_code == 404
            # KPIs and events arrived before the recording failed
            assert d["results"] == {"fuel_kg": 0.125, "completion_pct": 100.0}
            assert d["status_reason"] == "end of cycle"
            assert [e["message"] for e in d["events"] if e["kind"] == "transition"] == [
                "armed -> running"]
            assert [a["name"] for a in d["alarms"]] == ["soc"]
            # the link heals: the copy resumes from the verified offset
            peer.tamper = None
            svc.copies.fetch(BENCH, "r-bad")
            transfer = json.loads((settings.runs_dir / "r-bad" / "transfer.json")
                                  .read_text())["files"]["recording.mf4"]
            assert transfer["state"] == "complete" and transfer["resumed_from"] == at
            assert transfer["corrupt_chunks"] == 3
            got = client.get("/api/runs/r-bad/recording.mf4", headers=b.viewer)
            assert hashlib.sha256(got.content).hexdigest() == sha["r-bad"]
            # events are not stored twice when the copy is fetched again
            svc.copies.fetch(BENCH, "r-bad")
            assert len(detail("r-bad")["alarms"]) == 1

            # corrupt once: asked again, the copy completes with the right digest
            sent: set[int] = set()

            def once(name: str, off: int, rep: bytes) -> bytes:
                if name == "recording.mf4" and off == 5 * CHUNK and off not in sent:
                    sent.add(off)
                    return _flip(rep)
                return rep

            peer.tamper = once
            svc.copies.fetch(BENCH, "r-once")
            transfer = json.loads((settings.runs_dir / "r-once" / "transfer.json")
                                  .read_text())["files"]["recording.mf4"]
            assert (transfer["state"], transfer["corrupt_chunks"]) == ("complete", 1)
            assert hashlib.sha256((settings.runs_dir / "r-once" / "recording.mf4")
                                  .read_bytes()).hexdigest() == sha["r-once"]

            # the link stops answering mid-transfer: the copy stops at what it verified
            cut = 11 * CHUNK
            peer.tamper = lambda name, off, rep: None if name == "recording.mf4" and \
                off >= cut else rep
            svc.copies.fetch(BENCH, "r-drop")
            rec = detail("r-drop")["files"]["recording.mf4"]
            assert rec["state"] == "failed" and rec["verified"] == cut, rec
            assert f"interrupted at {cut} of {SIZE} bytes" in rec["reason"]
            part = settings.runs_dir / "r-drop" / "recording.mf4.part"
            assert part.stat().st_size == cut
            peer.tamper = None
            svc.copies.fetch(BENCH, "r-drop")
            assert detail("r-drop")["has_recording"]
            transfer = json.loads((settings.runs_dir / "r-drop" / "transfer.json")
                                  .read_text())["files"]["recording.mf4"]
            assert transfer["resumed_from"] == cut
            assert hashlib.sha256((settings.runs_dir / "r-drop" / "recording.mf4")
                                  .read_bytes()).hexdigest() == sha["r-drop"]

            # a run the worker does not have: absent, with the worker's reason
            _add_run(svc, "r-none")
            svc.copies.fetch(BENCH, "r-none")
            rec = detail("r-none")["files"]["recording.mf4"]
            assert rec["state"] == "absent" and "has no run r-none" in rec["reason"]
            assert rec["text"].startswith("recording: not on the worker:")
            # the copier thread is still alive after all of it
            assert svc.copies.alive()
        finally:
            peer.close()


def _backend_process(settings: Settings, peer: Peer, log: Path,
                     **env: str) -> subprocess.Popen[bytes]:
    """``python -m backend`` on the settings' data dir, its zenoh connected to the peer."""
    full = {**os.environ, "PYTHONPATH": str(REPO),
            "HEVBENCH_DATA_DIR": str(settings.data_dir),
            "HEVBENCH_DATABASE_PATH": str(settings.database_path),
            "HEVBENCH_CYCLES_DIR": str(settings.cycles_dir),
            "HEVBENCH_VEHICLES_DIR": str(settings.vehicles_dir),
            "HEVBENCH_PORT": str(free_port()),
            "HEVBENCH_ZENOH_LISTEN": json.dumps([f"tcp/127.0.0.1:{free_port()}"]),
            "HEVBENCH_ZENOH_CONNECT": json.dumps([peer.listen]),
            "HEVBENCH_RERUN_ENABLED": "false", **env}
    with open(log, "ab") as out:
        return subprocess.Popen([sys.executable, "-m", "backend"], cwd=REPO, env=full,
                                stdout=out, stderr=subprocess.STDOUT)


@pytest.mark.timeout(300)
def test_backend_killed_mid_copy_resumes_after_restart(tmp_path: Path) -> None:
    """A backend process killed with SIGKILL in the middle of a copy (no clean stop, no
    last record) leaves a partial .part and the last transfer.json it saved; the restarted
    backend cuts the part back to that verified offset, resumes from it and ends with the
    worker's sha256."""
    settings = make_settings(tmp_path / "backend", free_port())
    root = tmp_path / "worker"
    folder = root / "runs" / "r-kill"
    _worker_run(root, "r-kill")
    size = 3 * 1024 * 1024  # at the throttle below, ~10 s of copying: the kill lands inside
    data = os.urandom(size)
    (folder / "recording.mf4").write_bytes(data)
    want_sha = hashlib.sha256(data).hexdigest()
    with TestClient(create_app(settings)) as client:  # the backend's database, the ended run
        _add_run(client.app.state.services, "r-kill")  # type: ignore[attr-defined]
    run_dir = settings.runs_dir / "r-kill"
    part = run_dir / "recording.mf4.part"
    log = tmp_path / "backend.log"

    def record() -> dict[str, Any]:
        rec: dict[str, Any] = read_transfer(run_dir).get("recording.mf4", {})
        return rec

    peer = Peer(None, root, credentials_dir(settings) / zenoh_auth.worker_identity(BENCH),
                alive=True)
    proc = None
    try:
        proc = _backend_process(settings, peer, log, HEVBENCH_TRANSFER_CHUNK_BYTES="16384",
                                HEVBENCH_TRANSFER_MAX_BYTES_S="300000")
        try:
            wait_for(lambda: record().get("state") == "fetching"
                     and (record().get("verified") or 0) >= 256 * 1024, 120.0,
                     "copy under way in the backend process", 0.05)
        except AssertionError:
            raise AssertionError(log.read_text(errors="replace")[-3000:]) from None
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(timeout=10) == -signal.SIGKILL
        # what the killed backend left: its last record (still "fetching") and a partial part
        rec = record()
        verified = rec["verified"]
        assert rec["state"] == "fetching" and rec["size"] == size, rec
        assert 0 < verified <= part.stat().st_size < size
        assert not (run_dir / "recording.mf4").exists()
        with open(part, "ab") as f:  # bytes after the verified offset are not trusted
            f.write(b"\xff" * 5000)
        # the restarted backend sees the bench alive and resumes the copy
        proc = _backend_process(settings, peer, log)
        try:
            wait_for(lambda: record().get("state") == "complete", 120.0,
                     "copy resumed and complete after the restart", 0.1)
        except AssertionError:
            raise AssertionError(f"{record()}\n{log.read_text(errors='replace')[-3000:]}"
                                 ) from None
        rec = record()
        assert rec["resumed_from"] == verified and rec["corrupt_chunks"] == 0, rec
        assert hashlib.sha256((run_dir / "recording.mf4").read_bytes()).hexdigest() == want_sha
        assert not part.exists()
        assert {n: st["state"] for n, st in read_transfer(run_dir).items()} == {
            "run.json": "complete", "events.json": "complete", "recording.mf4": "complete"}
    finally:
        if proc is not None:
            stop_processes([proc], 20.0)
        peer.close()
