"""The backend, unchanged, against the real worker process (instead of its worker double):
upload a cycle, start a run over HTTP, parameters, the run's KPIs and recording."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml  # type: ignore[import-untyped]
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.zenoh_identity import credentials_dir
from tests.backend.conftest import Backend, make_settings
from tests.worker.conftest import ROOT, free_port, wait_until, write_cycle

pytestmark = pytest.mark.timeout(240)


@pytest.fixture
def backend_and_worker(tmp_path: Path) -> Iterator[Backend]:
    port = free_port()
    settings = make_settings(tmp_path, port)
    cfg = yaml.safe_load((ROOT / "configs/benches/virtual.yaml").read_text())
    cfg["link"]["channel"] = f"be-{os.getpid()}-{port}"
    cfg["zenoh"] = {"connect": [f"tcp/127.0.0.1:{port}"],
                    "listen": [f"tcp/127.0.0.1:{free_port()}"],
                    # made with the backend's own first-start credentials (make_settings)
                    "identity": str(credentials_dir(settings) / "worker-virtual")}
    cfg["data_dir"] = str(settings.data_dir)
    cfg["loop"]["realtime"] = {"cpu_affinity": None, "sched_fifo": False, "lock_memory": False}
    cfg_path = tmp_path / "bench.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    with TestClient(create_app(settings)) as client:
        b = Backend(client, settings, port)
        log = open(tmp_path / "worker.log", "wb")  # noqa: SIM115
        proc = subprocess.Popen(
            [sys.executable, "-m", "realtime_worker", "serve", "--config", str(cfg_path),
             "--max-s", "150", "--log-level", "WARNING"], cwd=ROOT, stdout=log,
            stderr=subprocess.STDOUT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
        b.procs.append(proc)
        try:
            wait_until(lambda: b.bench("virtual").get("alive"), 30.0, "real worker alive")
            yield b
        finally:
            b.stop_workers()
            log.close()


def test_backend_runs_the_real_worker(backend_and_worker: Backend, tmp_path: Path) -> None:
    b = backend_and_worker
    c = b.client
    csv = write_cycle(tmp_path / "u.csv", duration_s=12).read_bytes()
    r = c.post("/api/cycles", headers=b.operator, data={"name": "urban12"},
               files={"file": ("urban12.csv", csv, "text/csv")})
    assert r.status_code == 201, r.text
    r = c.get("/api/benches/virtual/params", headers=b.viewer)
    assert r.status_code == 200, r.text
    r = c.post("/api/benches/virtual/runs", headers=b.operator,
               json={"cycle": "urban12", "vehicle": "golf_gte_p2", "ice_source": "bench",
                     "pace": "accelerated", "speed_factor": 3.0})
    assert r.status_code == 201, r.text
    run_id = r.json()["id"]
    r = c.patch("/api/benches/virtual/params", headers=b.operator,
                json={"values": {"soc_edrive_min": 0.3}})
    assert r.status_code == 200, r.text
    assert r.json()["accepted"] == {"soc_edrive_min": 0.3}
    r = c.patch("/api/benches/virtual/params", headers=b.operator,
                json={"values": {"soc_edrive_min": 5.0}})
    assert r.status_code == 422 and "soc_edrive_min = 5.0" in r.text
    run = wait_until(lambda: (x := c.get(f"/api/runs/{run_id}", headers=b.viewer).json())
                     .get("status") == "finished" and x, 90.0, "run finished in the backend")
    assert run["results"]["fuel_kg"] > 0 and run["results"]["ice_source"] == "bench"
    r = c.get(f"/api/runs/{run_id}/recording.mf4", headers=b.viewer)
    assert r.status_code == 200 and len(r.content) > 100_000
    # a refused command comes back as 409 with the worker's reason
    r = c.post("/api/benches/virtual/pause", headers=b.operator)
    assert r.status_code == 409 and "cannot pause" in r.text
