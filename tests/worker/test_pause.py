"""Pause on a worker that has been up longer than ``safety.max_pause_s``: the pause holds (the
limit counts from the pause, not from the worker's start), resume continues the run, and a
pause that really outlasts the limit aborts it with the reason; at real-time and accelerated
pace alike (the limit is wall-clock seconds). A limit of 1 s on a worker idle for 2 s stands
for the 600 s default on a worker up for hours."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from realtime_worker import contract as c
from tests.helpers import start_args
from tests.worker.conftest import inprocess_worker, wait_until

LIMIT_S = 1.0


def _call(w, method: str) -> c.Reply:  # type: ignore[no-untyped-def]
    return w.mailbox(c.make_request(method, {}))


@pytest.mark.parametrize("pace", [{"pace": "realtime"},
                                  {"pace": "accelerated", "speed_factor": 3.0}])
def test_pause_holds_resumes_and_times_out(tmp_path: Path, cycle_csv: Path,
                                           pace: dict[str, object]) -> None:
    w = inprocess_worker(tmp_path, safety={"max_pause_s": LIMIT_S})
    w.start()
    try:
        wait_until(lambda: w._t_bench > 2 * LIMIT_S, 30.0, "worker older than the limit")
        rep = w.mailbox(c.make_request("start", start_args(cycle_csv, "p", vehicle="golf_gte_p2",
                                                           **pace)))
        assert rep.ok, rep.error
        wait_until(lambda: w.state.value == "running", 30.0, "running")
        time.sleep(0.3)

        assert _call(w, "pause").ok
        t_model = w.run.sim.t_s
        time.sleep(0.5 * LIMIT_S)  # half the limit: still paused, model time stands still
        assert w.state.value == "paused", w.run.progress.end_reason
        assert w.run.sim.t_s == t_model

        assert _call(w, "resume").ok
        wait_until(lambda: w.run.sim.t_s > t_model + 0.2, 10.0, "model time runs again")
        assert w.state.value == "running"

        assert _call(w, "pause").ok  # a second pause gets a clock of its own
        time.sleep(0.5 * LIMIT_S)
        assert w.state.value == "paused"
        wait_until(lambda: w.last_run is not None and w.state.value == "aborted",
                   10.0 * LIMIT_S, "aborted by the pause limit")
        assert "paused longer than max_pause_s (1 s)" in w.last_run.progress.end_reason
    finally:
        w.request_shutdown("test done")
        assert w.join(30.0)
