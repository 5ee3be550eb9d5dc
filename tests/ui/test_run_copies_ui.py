"""History and the run page show the backend's copy of each run as it is: copied (downloads
offered), fetching (a percentage, no download), or still on the worker with the reason; never
a download that is not there."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

from playwright.sync_api import expect

from backend.repos import Run, RunStatus
from realtime_worker.contract import RunSpec
from tests.ui.conftest import Stack, login, shot

MB = 1_000_000


def _run(stack: Stack, run_id: str, files: dict[str, Any], started_at: float) -> None:
    svc = stack.app.state.services
    spec = RunSpec(cycle="nedc", vehicle="golf_gte_p2")
    svc.repo.add_run(Run(id=run_id, bench="cell9", spec=spec, status=RunStatus.finished,
                         status_reason="end of cycle", started_by="otto",
                         started_at=started_at, ended_at=started_at + 1180,
                         results={"fuel_kg": 0.61, "completion_pct": 100.0},
                         recording_path=None))
    folder = stack.settings.runs_dir / run_id
    folder.mkdir(parents=True)
    (folder / "transfer.json").write_text(json.dumps({"files": files}))
    if files["recording.mf4"]["state"] == "complete":
        shutil.copy(Path(__file__).parents[2] / "cycles" / "nedc.csv", folder / "recording.mf4")


def test_history_and_run_page_show_the_copy_state(page: Any, stack: Stack) -> None:
    """The copy state of three made-up runs, listed first (started in an hour); they are
    removed afterwards so that the session's other tests see only real runs."""
    try:
        now = time.time() + 3600  # listed first
        done = {"state": "complete", "size": 9000, "verified": 9000}
        _run(stack, "cell9-copied", {"run.json": done, "events.json": done,
                                     "recording.mf4": {**done, "size": 79 * MB}}, now)
        _run(stack, "cell9-fetching", {"run.json": done, "events.json": done, "recording.mf4": {
            "state": "fetching", "size": 79 * MB, "verified": 32 * MB}}, now - 10)
        _run(stack, "cell9-waiting", {"run.json": done, "events.json": {
            "state": "absent", "reason": "no events.json: the run ended without the worker "
                                         "writing its events"}, "recording.mf4": {
            "state": "failed", "size": 79 * MB, "verified": 12 * MB,
            "reason": "interrupted at 12000000 of 79000000 bytes: worker cell9 not reached"}},
             now - 20)
        login(page, stack, "vera")
        page.goto(f"{stack.url}/#/history")
        copied = page.locator("tr", has_text="cell9-copied")
        expect(copied.get_by_role("link", name="MDF4")).to_be_visible()
        waiting = page.locator("tr", has_text="cell9-waiting")
        expect(waiting.locator(".run-copy")).to_have_text(
            "recording: on the worker, not fetched: interrupted at 12000000 of 79000000 bytes: "
            "worker cell9 not reached")
        expect(waiting.get_by_role("link", name="MDF4")).to_have_count(0)
        expect(waiting.get_by_role("button", name="Open in viewer")).to_be_disabled()
        # nothing fetches it now: a 'fetching' record left behind shows as interrupted
        fetching = page.locator("tr", has_text="cell9-fetching")
        expect(fetching.locator(".run-copy")).to_have_text(
            "recording: on the worker, not fetched: interrupted at 41 % of 79.0 MB")
        shot(page, "history-copies")
        page.goto(f"{stack.url}/#/runs/cell9-waiting")
        expect(page.locator("#run-files")).to_contain_text("recording: on the worker, not fetched")
        expect(page.locator("#run-copies li")).to_have_text([  # the other files not copied
            "events: not on the worker: no events.json: the run ended without the worker writing "
            "its events"])
        shot(page, "run-copies", full_page=True)
    finally:
        for run_id in ("cell9-copied", "cell9-fetching", "cell9-waiting"):
            stack.app.state.services.repo.delete_run(run_id)
