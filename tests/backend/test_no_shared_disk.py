"""Backend and worker with no shared disk.

The real worker (``python -m realtime_worker serve``, virtual bench) runs in a mount namespace
of its own with its data dir on a private tmpfs (``unshare --mount`` + ``mount -t tmpfs``): the
backend, in this process with a data dir of its own, cannot see a byte of it. An uploaded
cycle travels to the worker as content; the finished run reaches the backend over zenoh
(manifest, 1 MiB chunks by offset, sha256 per chunk and per file) and History, KPIs, the MDF4
and CSV downloads are served from the backend's copy. A copy stopped mid-way by a backend
restart resumes from the verified offset (bytes past it are not trusted).

Real zenoh on loopback, real worker process, real SQLite; nothing mocked."""

from __future__ import annotations

import hashlib
import io
import json
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml  # type: ignore[import-untyped]
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.routers.runs import write_csv
from backend.settings import Settings
from backend.zenoh_identity import credentials_dir
from realtime_worker import contract as c
from realtime_worker.io import zenoh_auth
from tests.backend.conftest import REAL_BENCH, REPO, Backend, make_settings, short_cycle_csv
from tests.helpers import free_port, wait_for

pytestmark = [
    pytest.mark.timeout(240),
    pytest.mark.skipif(os.geteuid() != 0 or shutil.which("unshare") is None
                       or shutil.which("nsenter") is None,
                       reason="needs root, unshare(1) and nsenter(1) for a private mount "
                              "namespace"),
]
B = REAL_BENCH


class PrivateWorker:
    """The real worker in its own mount namespace, its data dir a tmpfs only it sees."""

    def __init__(self, tmp: Path, zenoh_port: int, identity: Path,
                 max_s: float = 200.0) -> None:
        self.data_dir = tmp / "worker-private"
        self.data_dir.mkdir()
        cfg = yaml.safe_load((REPO / "configs/benches/virtual.yaml").read_text())
        cfg["link"]["channel"] = f"ns-{os.getpid()}-{zenoh_port}"
        cfg["zenoh"] = {"connect": [f"tcp/127.0.0.1:{zenoh_port}"],
                        "listen": [f"tcp/127.0.0.1:{free_port()}"],
                        "identity": str(identity)}  # its own folder (not its data dir)
        cfg["data_dir"] = str(self.data_dir)
        # the tmpfs below holds 256 MiB: enough for these short runs, not the defaults
        cfg["storage"] = {"min_free_start_mb": 64, "low_free_mb": 32, "min_free_run_mb": 16}
        cfg["loop"]["realtime"] = {"cpu_affinity": None, "sched_fifo": False,
                                   "lock_memory": False}
        cfg_path = tmp / "private-bench.yaml"
        cfg_path.write_text(yaml.safe_dump(cfg))
        script = (f"mount -t tmpfs -o size=256m hevbench-private {shlex.quote(str(self.data_dir))}"
                  f" && exec {shlex.quote(sys.executable)} -m realtime_worker serve --config "
                  f"{shlex.quote(str(cfg_path))} --max-s {max_s} --log-level WARNING")
        self.log = tmp / "private-worker.log"
        with open(self.log, "wb") as out:
            # unshare execs sh, which execs python: the Popen pid is the worker's
            self.proc = subprocess.Popen(
                ["unshare", "--mount", "--propagation", "private", "sh", "-c", script],
                cwd=REPO, stdout=out, stderr=subprocess.STDOUT,
                env={**os.environ, "PYTHONPATH": str(REPO)})

    def read(self, rel: str) -> bytes:
        """A file as the worker sees it, from inside its mount namespace."""
        done = subprocess.run(["nsenter", "-t", str(self.proc.pid), "-m", "cat",
                               str(self.data_dir / rel)], capture_output=True, timeout=30)
        assert done.returncode == 0, done.stderr.decode(errors="replace")
        return done.stdout

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)


def _backend(settings: Settings, zport: int, client: TestClient, fresh: bool) -> Backend:
    if fresh:
        return Backend(client, settings, zport)
    b = Backend.__new__(Backend)  # the same database: log the existing users in again
    b.client, b.settings, b.zenoh_port, b.procs = client, settings, zport, []
    tokens = {}
    for name in ("vera", "otto"):
        r = client.post("/api/auth/login", json={"username": name, "password": "secret-pass"})
        assert r.status_code == 200, r.text
        tokens[name] = {"Authorization": f"Bearer {r.json()['token']}"}
    client.cookies.clear()
    b.viewer, b.operator = tokens["vera"], tokens["otto"]
    return b


def _files(b: Backend, run_id: str) -> dict[str, Any]:
    files: dict[str, Any] = b.client.get(f"/api/runs/{run_id}", headers=b.viewer).json()["files"]
    return files


def test_uploaded_cycle_run_copied_over_zenoh_and_resumed(tmp_path: Path) -> None:
    zport = free_port()
    settings = make_settings(tmp_path / "backend", zport)
    worker = PrivateWorker(tmp_path, zport,
                           credentials_dir(settings) / zenoh_auth.worker_identity(B))
    try:
        with TestClient(create_app(settings)) as client:
            b = _backend(settings, zport, client, fresh=True)
            try:
                wait_for(lambda: b.bench(B).get("alive"), 30.0, "private worker alive", 0.1)
            except AssertionError:
                raise AssertionError(worker.log.read_text(errors="replace")) from None
            # the worker's data dir holds files only inside its namespace
            assert list(worker.data_dir.iterdir()) == []

            # a bad uploaded cycle is refused by the worker's own reader, naming the line
            svc = client.app.state.services  # type: ignore[attr-defined]
            rep = svc.link.call(B, "start", {"spec": {"cycle": "bad", "vehicle": "golf_gte_p2"},
                                             "cycle_csv": "time_s,speed_kmh\n0,0\n1,-5\n"})
            assert not rep.ok and rep.error.code is c.ErrorCode.BAD_REQUEST, rep
            assert "uploaded cycle 'bad'" in rep.error.message
            assert "line 3: speed_kmh is negative" in rep.error.message

            csv_text = short_cycle_csv(8)
            b.upload_cycle("short8", csv_text)
            r = client.post(f"/api/benches/{B}/runs", headers=b.operator,
                            json={"cycle": "short8", "vehicle": "golf_gte_p2",
                                  "pace": "accelerated", "speed_factor": 2.0})
            assert r.status_code == 201, r.text
            run_id = r.json()["id"]
            # the worker runs the content it was sent, under the upload's name
            wait_for(lambda: b.bench(B).get("status", {}).get("run_id") == run_id, 20.0,
                     "run started")
            assert b.bench(B)["status"]["cycle"] == "short8"
            try:
                run = wait_for(lambda: (d := client.get(f"/api/runs/{run_id}",
                                                        headers=b.viewer).json())
                               ["status"] == "finished" and d["has_recording"] and d, 90.0,
                               "run finished and copied")
            except AssertionError:
                detail = client.get(f"/api/runs/{run_id}", headers=b.viewer).json()
                raise AssertionError(f"{detail}\n{worker.log.read_text(errors='replace')}"
                                     ) from None
            assert list(worker.data_dir.iterdir()) == []  # still nothing on our side
            worker_mf4 = worker.read(f"runs/{run_id}/recording.mf4")
            assert json.loads(worker.read(f"runs/{run_id}/run.json"))["cycle"] == "short8"

            # History and KPIs from the backend's copy of run.json
            page = client.get("/api/runs", headers=b.viewer, params={"bench": B}).json()
            (listed,) = [x for x in page["items"] if x["id"] == run_id]
            assert listed["results"] and listed["results"]["fuel_kg"] >= 0.0
            assert listed["completion_pct"] == pytest.approx(100.0)
            assert run["status_reason"].startswith("end of cycle")
            assert {n: f["state"] for n, f in run["files"].items()} == {
                "run.json": "complete", "events.json": "complete",
                "recording.mf4": "complete"}
            assert run["files"]["recording.mf4"]["text"].startswith("recording: copied")
            # the events the worker kept for the run are in the history once (no duplicates
            # of those received live)
            kinds = [e["kind"] for e in run["events"]]
            assert "transition" in kinds
            texts = [(e["kind"], e["message"], e["t_model_s"]) for e in run["events"]]
            assert len(texts) == len(set(texts))

            # the MDF4 download is the worker's file, byte for byte
            got = client.get(f"/api/runs/{run_id}/recording.mf4", headers=b.viewer)
            assert got.status_code == 200
            manifest = svc.link.get_manifest(B, run_id, 10.0)
            want_sha = manifest.file("recording.mf4").sha256
            assert hashlib.sha256(got.content).hexdigest() == want_sha \
                == hashlib.sha256(worker_mf4).hexdigest()
            # the CSV download equals the CSV of the worker's own MDF4
            worker_copy = tmp_path / "worker-recording.mf4"
            worker_copy.write_bytes(worker_mf4)
            write_csv(worker_copy, tmp_path / "worker.csv")
            csv = client.get(f"/api/runs/{run_id}/export.csv", headers=b.viewer)
            assert csv.status_code == 200
            assert csv.content == (tmp_path / "worker.csv").read_bytes()
            rows = csv.content.count(b"\n") - 1
            assert rows == json.loads(worker.read(f"runs/{run_id}/run.json"))[
                "results"]["recording"]["rows"]
            decimated = client.get(f"/api/runs/{run_id}/export.csv",
                                   headers=b.viewer, params={"rate_hz": 10})
            assert decimated.status_code == 200 and io.StringIO(decimated.text).readline() \
                .startswith("time_s [s],")

        # The backend loses its copy and fetches again, slowly: stopped mid-way, the copy
        # keeps what was verified and resumes from there after a restart.
        folder = settings.runs_dir / run_id
        shutil.rmtree(folder)
        slow = settings.model_copy(update={"transfer_chunk_bytes": 16 * 1024,
                                           "transfer_max_bytes_s": 150_000.0})
        with TestClient(create_app(slow)) as client:
            b = _backend(slow, zport, client, fresh=False)
            # the bench comes alive: every ended run without a complete copy is fetched
            st = wait_for(lambda: (f := _files(b, run_id)).get("recording.mf4", {})
                          .get("state") == "fetching" and (f["recording.mf4"]["verified"] or 0)
                          > 64 * 1024 and f, 60.0, "recording copy under way")
            assert "recording: fetching" in st["recording.mf4"]["text"]
            # never offered before it is complete
            assert client.get(f"/api/runs/{run_id}/recording.mf4",
                              headers=b.viewer).status_code == 404
        transfer = json.loads((folder / "transfer.json").read_text())["files"]
        rec = transfer["recording.mf4"]
        verified = rec["verified"]
        part = folder / "recording.mf4.part"
        assert rec["state"] == "pending" and "backend stopped" in rec["reason"]
        assert 0 < verified < len(worker_mf4) and part.stat().st_size == verified
        assert not (folder / "recording.mf4").exists()
        with open(part, "ab") as f:  # bytes after the verified offset are not trusted
            f.write(b"\xff" * 5000)
        with TestClient(create_app(settings)) as client:
            b = _backend(settings, zport, client, fresh=False)
            wait_for(lambda: client.get(f"/api/runs/{run_id}", headers=b.viewer).json()
                     ["has_recording"], 60.0, "copy resumed and complete")
            rec = json.loads((folder / "transfer.json").read_text())["files"]["recording.mf4"]
            assert rec["state"] == "complete" and rec["resumed_from"] == verified
            got = client.get(f"/api/runs/{run_id}/recording.mf4", headers=b.viewer)
            assert hashlib.sha256(got.content).hexdigest() == want_sha
            assert not part.exists()
    finally:
        worker.stop()
    assert worker.proc.returncode == 0, worker.log.read_text(errors="replace")[-3000:]
