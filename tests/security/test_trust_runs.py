"""A stall is not the end of a run, and a run is deleted only by its owner or an admin, never
while its worker may still be recording or its copy is being fetched, each attempt audited.
Real backend, real worker process (SIGSTOP / SIGCONT for the stall), real SQLite."""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Any

import pytest

from backend.fleet import WORKER_LOST
from backend.run_copies import read_transfer
from tests.backend.conftest import Backend, short_cycle_csv
from tests.helpers import wait_for
from tests.security.trust_stack import B, real_stack, run_of, start_run

pytestmark = pytest.mark.timeout(300)
# Offline pace: no deadline for the loop to miss, so a stall is only the backend's problem.
OFFLINE_RUN = {"cycle": "wltc_class3b", "vehicle": "golf_gte_p2", "pace": "offline"}


def _delete(b: Backend, run_id: str, headers: dict[str, str]) -> Any:
    return b.client.delete(f"/api/runs/{run_id}", params={"confirm": run_id},
                           headers=headers)


def _copied(b: Backend, run_id: str) -> bool:
    files = run_of(b, run_id)["files"]  # empty while the run is active
    return bool(files.get("recording.mf4", {}).get("state") == "complete")


def _stall_until_lost(b: Backend, run_id: str) -> None:
    """SIGSTOP the worker until the backend gives the run up (longer than bench_stale_s and
    than the zenoh lease, so the liveliness token goes too)."""
    b.procs[-1].send_signal(signal.SIGSTOP)
    wait_for(lambda: run_of(b, run_id)["status_reason"] == WORKER_LOST, 10.0, "run lost")
    assert run_of(b, run_id)["status"] == "aborted" and b.bench(B)["locked_by"] is None
    time.sleep(2.0)


def test_a_stalled_worker_gets_its_run_and_lock_back(tmp_path: Path) -> None:
    with real_stack(tmp_path) as b:
        run_id = start_run(b, b.operator, OFFLINE_RUN)
        _stall_until_lost(b, run_id)
        b.procs[-1].send_signal(signal.SIGCONT)
        wait_for(lambda: run_of(b, run_id)["status"] == "running", 15.0, "run running again")
        run = run_of(b, run_id)
        assert run["status_reason"] is None and run["ended_at"] is None
        assert b.bench(B)["locked_by"] == "otto"
        assert any(e["kind"] == "worker_back" and "lock back to otto" in e["message"]
                   for e in run["events"]), run["events"]
        r = b.client.post(f"/api/benches/{B}/pause", headers=b.operator2)
        assert r.status_code == 409 and "locked by otto" in r.text
        assert b.client.post(f"/api/benches/{B}/abort", headers=b.operator).status_code == 200
        wait_for(lambda: run_of(b, run_id)["status"] == "aborted", 15.0, "aborted by otto")
        assert run_of(b, run_id)["status_reason"] != WORKER_LOST


def test_no_delete_while_the_worker_may_still_record(tmp_path: Path) -> None:
    with real_stack(tmp_path) as b:
        run_id = start_run(b, b.operator, OFFLINE_RUN)
        _stall_until_lost(b, run_id)
        try:
            for who in (b.operator, b.admin):
                r = _delete(b, run_id, who)
                assert r.status_code == 409 and "last reported it running" in r.text, r.text
        finally:
            b.procs[-1].send_signal(signal.SIGCONT)
        wait_for(lambda: run_of(b, run_id)["status"] == "running", 15.0, "run running again")
        r = _delete(b, run_id, b.admin)
        assert r.status_code == 409 and "is running" in r.text, r.text
        assert b.client.post(f"/api/benches/{B}/abort", headers=b.operator).status_code == 200
        wait_for(lambda: run_of(b, run_id)["status"] == "aborted", 15.0, "aborted by otto")
        audit = b.client.get(f"/api/benches/{B}/audit", headers=b.viewer).json()
        refused = [a for a in audit if a["name"] == "run.delete" and a["run_id"] == run_id]
        assert len(refused) == 3 and not any(a["accepted"] for a in refused)
        assert {a["username"] for a in refused} == {"otto", "admin"}
        wait_for(lambda: _copied(b, run_id),
                 60.0, "the recording copied")
        wait_for(lambda: b.client.app.state.services.copies.current is None, 10.0, "idle")
        assert _delete(b, run_id, b.operator).status_code == 200


def test_delete_by_owner_or_admin_only_not_while_copying_audited(tmp_path: Path) -> None:
    # Small chunks under a bandwidth cap keep the recording's copy going for seconds.
    with real_stack(tmp_path, transfer_max_bytes_s=100_000.0,
                    transfer_chunk_bytes=16_384) as b:
        copies = b.client.app.state.services.copies
        b.upload_cycle("short8", short_cycle_csv(8))
        spec = {"cycle": "short8", "vehicle": "golf_gte_p2", "pace": "accelerated",
                "speed_factor": 4.0}
        otto_run = start_run(b, b.operator, spec)

        def recording_in_flight() -> bool:
            # `copies.current` alone is set for a fetch that may end at once (the worker's
            # manifest not ready yet): wait for the recording's bytes to be moving, with
            # most of them still to come.
            st = read_transfer(b.settings.runs_dir / otto_run).get("recording.mf4", {})
            return (copies.current == otto_run and st.get("state") == "fetching"
                    and int(st.get("verified") or 0) < int(st.get("size") or 0) // 2)
        wait_for(recording_in_flight, 30.0, "the copy of otto's recording under way")
        r = _delete(b, otto_run, b.operator2)
        assert r.status_code == 403 and "only they or an admin" in r.text
        r = _delete(b, otto_run, b.operator)
        assert r.status_code == 409 and "being copied" in r.text, r.text
        wait_for(lambda: _copied(b, otto_run),
                 60.0, "copy complete")
        wait_for(lambda: copies.current is None, 10.0, "copies idle")
        assert _delete(b, otto_run, b.operator).status_code == 200
        olga_run = start_run(b, b.operator2, spec)
        wait_for(lambda: _copied(b, olga_run),
                 60.0, "copy of olga's run complete")
        wait_for(lambda: copies.current is None, 10.0, "copies idle")
        assert _delete(b, olga_run, b.admin).status_code == 200
        assert b.client.get(f"/api/runs/{olga_run}", headers=b.viewer).status_code == 404
        audit = [(a["username"], a["run_id"], a["accepted"], a["old"])
                 for a in b.client.get(f"/api/benches/{B}/audit", headers=b.viewer).json()
                 if a["name"] == "run.delete"]
        assert audit == [("admin", olga_run, True, "finished"),
                         ("otto", otto_run, True, "finished"),
                         ("otto", otto_run, False, "finished"),
                         ("olga", otto_run, False, "finished")]
