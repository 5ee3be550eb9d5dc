"""A real worker process under the faults that used to go unnoticed or kill it:

- the loop stalls (the process SIGSTOPped): with the lateness policy of a hardware bench the
  real-time run is a safe stop whose reason names the late cycle; with trips off (the virtual
  bench's YAML) the missed cycles are skipped, never run back to back, and an event says how
  much wall time had no step;
- the run folder is removed mid-run: the run is faulted with that reason, the worker stays up
  and starts the next run;
- free space: a start is refused below ``storage.min_free_start_mb``, a run alarms below
  ``low_free_mb`` and is safe-stopped below ``min_free_run_mb`` (thresholds set above the
  disk's real free space).
"""

from __future__ import annotations

import json
import shutil
import signal
import time
from pathlib import Path
from typing import Any

import pytest
import yaml  # type: ignore[import-untyped]

from realtime_worker import contract as c
from tests.security.worker_rig import running_rig
from tests.worker.conftest import ROOT, Rig, wait_until, write_cycle
from tests.worker.test_run import DONE

pytestmark = pytest.mark.timeout(240)
NO_RT = {"cpu_affinity": None, "sched_fifo": False, "lock_memory": False}


def _loop(**lateness: Any) -> dict[str, Any]:
    loop = yaml.safe_load((ROOT / "configs/benches/virtual.yaml").read_text())["loop"]
    return {**loop, "realtime": NO_RT, "lateness": lateness}


def _running_for(rig: Rig, run_id: str, model_s: float) -> None:
    wait_until(lambda: rig.col.state_is(c.RunState.RUNNING, run_id=run_id)
               and (rig.col.last_status() or c.Status(c.RunState.IDLE)).t_s >= model_s,
               60.0, f"run {run_id} past {model_s} s")


def _stall(rig: Rig, seconds: float) -> None:
    rig.worker.signal(signal.SIGSTOP)
    time.sleep(seconds)
    rig.worker.signal(signal.SIGCONT)


def _alarms(rig: Rig, run_id: str, severity: c.Severity) -> list[str]:
    return [e.text for e in rig.col.events_of(run_id)
            if e.kind is c.EventKind.ALARM and e.severity is severity]


def _run_json(rig: Rig, run_id: str) -> dict[str, Any]:
    return json.loads((rig.data_dir / "runs" / run_id / "run.json").read_text())


def _next_run_finishes(rig: Rig, tmp: Path) -> None:
    assert rig.worker.proc is not None and rig.worker.proc.poll() is None
    rig.call("reset")
    run_id = rig.start_run(str(write_cycle(tmp / "next.csv", 6)))
    assert rig.wait_state(run_id, *DONE, timeout_s=90).state is c.RunState.FINISHED


def test_a_stalled_real_time_loop_is_a_safe_stop_naming_the_late_cycle(tmp_path: Path) -> None:
    """50 ms of SIGSTOP against a 40 ms limit (a busy shared machine stalls the unprivileged
    loop for 10-30 ms on its own; one that stalls it longer trips the same rule)."""
    with running_rig(tmp_path, loop=_loop(max_late_ms=40.0, max_share=0.0)) as rig:
        run_id = rig.start_run(str(write_cycle(tmp_path / "u.csv", 24)), pace="realtime")
        _running_for(rig, run_id, 1.0)
        _stall(rig, 0.05)
        st = rig.wait_state(run_id, c.RunState.ABORTED, c.RunState.FINISHED, timeout_s=30)
        assert st.state is c.RunState.ABORTED, st
        reason = _run_json(rig, run_id)["reason"]
        assert reason.startswith("real-time loop late: cycle ") and "(limit 40 ms)" in reason
        late_ms = float(reason.split(" started ")[1].split(" ms late")[0])
        assert late_ms > 40.0
        wait_until(lambda: _alarms(rig, run_id, c.Severity.CRITICAL), 5.0, "critical alarm")
        assert _alarms(rig, run_id, c.Severity.CRITICAL)[0] == f"lateness shutdown: {reason}"
        _next_run_finishes(rig, tmp_path)


def test_without_trips_a_stall_skips_the_missed_cycles_and_says_so(tmp_path: Path) -> None:
    with running_rig(tmp_path, loop=_loop(max_late_ms=0.0, max_share=0.0)) as rig:
        run_id = rig.start_run(str(write_cycle(tmp_path / "u.csv", 6)), pace="realtime")
        _running_for(rig, run_id, 1.0)
        _stall(rig, 0.3)
        assert rig.wait_state(run_id, *DONE, timeout_s=90).state is c.RunState.FINISHED
        loop = _run_json(rig, run_id)["results"]["loop"]
        assert loop["skipped_cycles"] >= 250, loop  # the 300 ms were skipped, not caught up
        said = [e.text for e in rig.col.events_of(run_id) if "cycle(s) skipped" in e.text]
        assert said and all("behind the wall clock" in t for t in said), said


def test_the_run_folder_vanishing_faults_the_run_and_the_worker_stays_up(
        tmp_path: Path) -> None:
    with running_rig(tmp_path) as rig:
        run_id = rig.start_run(str(write_cycle(tmp_path / "u.csv", 24)), pace="realtime")
        _running_for(rig, run_id, 0.5)
        shutil.rmtree(rig.data_dir / "runs" / run_id)
        st = rig.wait_state(run_id, c.RunState.FAULT, timeout_s=30)
        assert any("vanished during the run" in a for a in st.alarms), st
        data = _run_json(rig, run_id)  # written again, into a new folder of the same name
        assert data["state"] == "fault" and "vanished" in data["reason"]
        assert "vanished" in data["results"]["recording"]["lost"]
        assert _alarms(rig, run_id, c.Severity.CRITICAL)
        _next_run_finishes(rig, tmp_path)


def _storage(**mb: float) -> dict[str, float]:
    return {"min_free_start_mb": 0.0, "low_free_mb": 0.0, "min_free_run_mb": 0.0, **mb}


HUGE_MB = 1e12  # more than any disk here


def test_a_start_below_the_free_space_floor_is_refused(tmp_path: Path) -> None:
    with running_rig(tmp_path, storage=_storage(min_free_start_mb=HUGE_MB)) as rig:
        rep = rig.call("start", {"spec": {"cycle": "nedc", "pace": "offline"}})
        assert not rep.ok and rep.error is not None
        assert rep.error.code is c.ErrorCode.REFUSED
        assert "storage.min_free_start_mb" in rep.error.message, rep.error.message
        assert "MiB free for" in rep.error.message
        # the status says so too (the console's Start button shows the reason)
        st = rig.col.last_status()
        assert st is not None and any("storage.min_free_start_mb" in why
                                      for why in st.refused.values()), st
        assert not (rig.data_dir / "runs").exists() or not any((rig.data_dir / "runs").iterdir())
        assert rig.worker.proc is not None and rig.worker.proc.poll() is None


def test_low_free_space_during_a_run_alarms_then_stops_it(tmp_path: Path) -> None:
    with running_rig(tmp_path, storage=_storage(low_free_mb=HUGE_MB)) as rig:
        run_id = rig.start_run(str(write_cycle(tmp_path / "u.csv", 6)))
        assert rig.wait_state(run_id, *DONE, timeout_s=90).state is c.RunState.FINISHED
        warn = _alarms(rig, run_id, c.Severity.WARNING)
        assert [w for w in warn if w.startswith("storage low: ")], warn
    with running_rig(tmp_path / "b", storage=_storage(min_free_run_mb=HUGE_MB)) as rig:
        run_id = rig.start_run(str(write_cycle(tmp_path / "u.csv", 24)), pace="realtime")
        st = rig.wait_state(run_id, c.RunState.ABORTED, timeout_s=30)
        assert any("below storage.min_free_run_mb" in a for a in st.alarms), st
        data = _run_json(rig, run_id)
        assert data["results"]["recording"]["journal_kept"] == ""  # finalised and verified
        assert (rig.data_dir / "runs" / run_id / "recording.mf4").is_file()
