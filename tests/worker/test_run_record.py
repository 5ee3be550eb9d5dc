"""What a run records about itself, with the real worker process: how much of the cycle it
drove (a Stop at a few % is partial, a run to the end is 100 %), and the parameter set it ran
with (the values at start, those edited away from the vehicle's defaults, the live edits in
model time), also for an edit carried over from an earlier run and after a reset."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from realtime_worker import contract as c
from tests.helpers import start_args
from tests.worker.conftest import Rig, wait_until, write_cycle

pytestmark = pytest.mark.timeout(240)
DONE = (c.RunState.FINISHED, c.RunState.ABORTED, c.RunState.FAULT)
NAME = "soc_edrive_min"


def _run_json(r: Rig, run_id: str) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((r.data_dir / "runs" / run_id / "run.json").read_text())
    return data


def _default(r: Rig, name: str) -> float:
    schema = r.link.get_schema("virtual", 5.0)
    d = next(p for p in schema.parameters if p.name == name)
    assert d.default is not None and d.description, d  # the schema states both
    return float(d.default)


def test_stop_at_a_few_percent_and_the_parameter_set(rig: Rig, tmp_path: Path) -> None:
    cyc = write_cycle(tmp_path / "u60.csv", duration_s=60).resolve()
    default = _default(rig, NAME)
    start = rig.call("start", start_args(cyc, vehicle="golf_gte_p2", pace="accelerated",
                                         speed_factor=2.0))
    assert start.ok, start.error
    run_id = str(start.result["run_id"])
    # a fresh worker: the run starts from the vehicle's defaults, nothing edited
    assert start.result["params"][NAME] == pytest.approx(default)
    assert start.result["params_edited"] == {}
    rig.wait_state(run_id, c.RunState.RUNNING)
    wait_until(lambda: (s := rig.col.last_status()) is not None and s.t_s >= 1.0, 30.0,
               "1 s of model time")
    edit = round(default + 0.05, 3)
    rep = rig.call("set_params", {"values": {NAME: edit}})
    assert rep.ok and rep.result["accepted"] == {NAME: edit}, rep
    wait_until(lambda: (s := rig.col.last_status()) is not None and s.t_s >= 2.0, 30.0,
               "2 s of model time")
    assert rig.call("stop", {"reason": "enough"}).ok
    st = rig.wait_state(run_id, *DONE)
    assert st.state is c.RunState.FINISHED  # a Stop finishes the run ...
    data = _run_json(rig, run_id)
    res = data["results"]
    # ... at a few % of the cycle, in model time
    assert 2.0 / 60 * 100 <= res["completion_pct"] < 15.0, res["completion_pct"]
    assert res["completion_pct"] == pytest.approx(100 * res["duration_s"] / 60.0)
    assert st.progress == pytest.approx(res["completion_pct"] / 100, abs=0.02)
    # the set it started with, and the live edit at its model time
    assert data["params"][NAME] == pytest.approx(default) and data["params_edited"] == {}
    changes = res["param_changes"]
    assert [(ch["name"], ch["old"], ch["new"]) for ch in changes] == [(NAME, default, edit)]
    assert 1.0 <= changes[0]["t_s"] < 2.5
    assert rig.call("reset").ok

    # The edit stays in force for the next run, which records it as edited.
    cyc8 = write_cycle(tmp_path / "u8.csv", duration_s=8).resolve()
    start = rig.call("start", start_args(cyc8, vehicle="golf_gte_p2", pace="accelerated",
                                         speed_factor=4.0))
    assert start.ok, start.error
    run2 = str(start.result["run_id"])
    assert start.result["params"][NAME] == pytest.approx(edit)
    assert start.result["params_edited"] == {NAME: {"value": edit, "default": default}}
    st = rig.wait_state(run2, *DONE)
    data = _run_json(rig, run2)
    assert st.state is c.RunState.FINISHED and data["reason"] == "end of cycle"
    assert data["results"]["completion_pct"] == 100.0  # to the end of the cycle
    assert data["results"]["param_changes"] == []
    assert data["params_edited"] == {NAME: {"value": edit, "default": default}}

    # Back to the default (a reset): the next run starts with nothing edited.
    assert rig.call("set_params", {"values": {NAME: default}}).ok
    assert rig.call("reset").ok
    start = rig.call("start", start_args(cyc8, vehicle="golf_gte_p2", pace="accelerated",
                                         speed_factor=4.0))
    assert start.ok and start.result["params_edited"] == {}, start
    rig.wait_state(str(start.result["run_id"]), *DONE)
