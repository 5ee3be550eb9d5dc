"""Runs left active by an earlier backend whose bench never returns are aborted (worker lost).

A killed (SIGKILL) or hung (SIGSTOP) worker is tested with the real worker in
test_real_worker.py."""

from __future__ import annotations

import time

import pytest

from tests.backend.conftest import wait_for

pytestmark = pytest.mark.timeout(60)


def test_run_left_active_by_earlier_backend_is_aborted_if_bench_never_returns(
        tmp_path) -> None:  # type: ignore[no-untyped-def]
    from fastapi.testclient import TestClient

    from backend.app import create_app
    from backend.db import Database
    from backend.repos import Repo, Run, RunStatus
    from realtime_worker.contract import RunSpec
    from tests.backend.conftest import free_port, make_settings

    settings = make_settings(tmp_path, free_port())
    db = Database(settings.database_path)
    db.migrate()
    Repo(db).add_run(Run("ghost-run", "ghost", RunSpec(cycle="nedc", vehicle="v"),
                         RunStatus.running, None, "otto", time.time(), None, None, None))
    db.close()
    with TestClient(create_app(settings)) as client:
        repo = client.app.state.services.repo  # type: ignore[attr-defined]
        run = wait_for(lambda: (r := repo.get_run("ghost-run")).status is RunStatus.aborted
                       and r, 15.0, "orphan run aborted")
        assert run.status_reason == "worker lost"
