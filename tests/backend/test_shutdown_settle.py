"""A run the worker ended (run.json holds the terminal state) but whose final status never
reached the backend gets its true end when the backend shuts down, not "stopping" until the
next start."""

from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path

from fastapi.testclient import TestClient

from backend.app import create_app
from backend.repos import Run, RunStatus
from realtime_worker.contract import RunSpec
from realtime_worker.runtime.recorder import run_dir_for, write_run_json
from tests.backend.conftest import free_port, make_settings


def test_backend_shutdown_settles_runs_from_run_json(tmp_path: Path) -> None:
    settings = make_settings(tmp_path, free_port())
    with TestClient(create_app(settings)) as client:
        repo = client.app.state.services.repo
        now = time.time()
        for run_id, status in (("ended-1", RunStatus.stopping), ("live-1", RunStatus.running)):
            repo.add_run(Run(id=run_id, bench="b1", spec=RunSpec(cycle="nedc", vehicle="v"),
                             status=status,
                             status_reason=None, started_by="otto", started_at=now,
                             ended_at=None, results=None, recording_path=None))
        write_run_json(run_dir_for(settings.runs_dir, "ended-1"),
                       {"state": "aborted", "reason": "worker shutdown: SIGTERM",
                        "results": {"distance_m": 12.5}})
        write_run_json(run_dir_for(settings.runs_dir, "live-1"), {"state": "running"})
    with sqlite3.connect(settings.database_path) as db:
        rows = dict(((r[0]), (r[1], r[2], r[3])) for r in db.execute(
            "SELECT id, status, status_reason, results_json FROM runs"))
    assert rows["ended-1"][:2] == ("aborted", "worker shutdown: SIGTERM")
    assert json.loads(rows["ended-1"][2]) == {"distance_m": 12.5}
    assert rows["live-1"][0] == "running"  # not ended by its worker: left for the watchdog
