"""Loop + params + limits + supervisor + recorder together, with a small fake plant:
a NaN fault mid-run must end in a safe stop, an aborted run and a complete recording."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from asammdf import MDF

from realtime_worker.contract import Pace, ParamType
from realtime_worker.runtime.limits import LimitConfig, LimitMonitor
from realtime_worker.runtime.loop import Loop, LoopConfig
from realtime_worker.runtime.recorder import MDF_NAME, Recorder, write_run_json
from realtime_worker.runtime.supervisor import Command, RunState, Supervisor
from realtime_worker.setup.param_store import ParamDef, ParamGroup, ParamStore


@dataclass(frozen=True)
class Ch:
    name: str
    unit: str


CHANNELS = (Ch("pedal", "1"), Ch("em_torque_nm", "N.m"), Ch("dyno_speed_rad_s", "rad/s"),
            Ch("ice_speed_rad_s", "rad/s"), Ch("clutch_open", "1"))


class FakePlant:
    """Stands in for model + bench: the SafeStopTarget the supervisor drives."""

    def __init__(self) -> None:
        self.pedal = 0.3
        self.em_torque_nm = 50.0
        self.dyno_rad_s = 300.0
        self.clutch_open = 0.0
        self.fault_at_k = 1000
        self.marked: tuple[RunState, str] | None = None
        self.rec: Recorder | None = None

    def set_pedal(self, pedal_01: float) -> None:
        self.pedal = pedal_01

    def set_em_torque_nm(self, torque_nm: float) -> None:
        self.em_torque_nm = torque_nm

    def open_clutches(self) -> None:
        self.clutch_open = 1.0

    def dyno_speed_rad_s(self) -> float:
        return self.dyno_rad_s

    def set_dyno_speed_rad_s(self, speed_rad_s: float) -> None:
        self.dyno_rad_s = speed_rad_s

    def flush_recorder(self) -> None:
        assert self.rec is not None
        self.rec.request_flush()

    def mark_run(self, state: RunState, reason: str) -> None:
        self.marked = (state, reason)

    def row(self, k: int) -> tuple[float, ...]:
        ice = math.nan if k == self.fault_at_k else self.dyno_rad_s
        return (self.pedal, self.em_torque_nm, self.dyno_rad_s, ice, self.clutch_open)


def test_nan_fault_safe_stops_and_recording_is_complete(tmp_path: Path) -> None:
    plant = FakePlant()
    events: list[tuple[float, str, str]] = []
    rec = Recorder(tmp_path / "run1", CHANNELS, dt_s=0.001, metadata={"run_id": "run1"})
    plant.rec = rec
    sup = Supervisor(plant, ramp_rate_rad_s2=3000.0, on_event=events.append)
    limits = LimitMonitor([LimitConfig(channel="ice_speed_rad_s", warn_high=800.0,
                                       shutdown_high=900.0)], [c.name for c in CHANNELS])
    params = ParamStore([ParamDef(name="em_torque_cmd_nm", type=ParamType.FLOAT, unit="N.m",
                                  lo=-200, hi=200, default=50.0, live=True,
                                  group=ParamGroup.HEV_ECU)])
    loop: Loop
    last: list[tuple[float, ...]] = [plant.row(-1)]

    def between(k: int, t_s: float) -> None:
        params.apply_pending(t_s, run_active=sup.state is RunState.RUNNING)

    def step(k: int, t_s: float, period_s: float) -> None:
        sup.on_alarms(limits.check(t_s, last[0]))  # supervisor checks on the latest read
        sup.tick(t_s, 0.001)
        if k == 500:
            params.submit({"em_torque_cmd_nm": 80.0}, run_active=True, t_s=t_s)
        if not sup.stopping and sup.state is RunState.RUNNING:
            plant.em_torque_nm = float(params.get("em_torque_cmd_nm"))
        r = plant.row(k)
        last[0] = r
        if not rec.push(r):
            sup.alarm_shutdown(t_s, "recorder overflow")
        while params.events:
            rec.push_event(*params.events.popleft()[:3])
        while events:
            rec.push_event(*events.pop(0))
        if sup.state in (RunState.ABORTED, RunState.FINISHED, RunState.FAULT):
            loop.request_stop()

    rec.start()
    assert sup.command(Command.ARM).ok and sup.command(Command.START).ok
    loop = Loop(step, LoopConfig(mode=Pace.ACCELERATED, speed_factor=20.0),
                between_steps=between)
    snap = loop.run(max_steps=5000)
    rec.close()
    assert rec.ok
    assert sup.state is RunState.ABORTED
    assert plant.marked is not None and "ice_speed_rad_s shutdown" in plant.marked[1]
    rep = rec.finalise()
    write_run_json(tmp_path / "run1", {"state": sup.state.value, "reason": sup.reason,
                                       "rows": rep.rows})
    # NaN read at k=1000 -> checked in step 1001; ramp 300 rad/s at 3000 rad/s^2 = 100 ms
    assert rep.rows == snap.cycles and 1090 < rep.rows < 1110
    with MDF(tmp_path / "run1" / MDF_NAME) as mdf:
        dyno = mdf.get("dyno_speed_rad_s").samples
        pedal = mdf.get("pedal").samples
        em = mdf.get("em_torque_nm").samples
        t = mdf.get("pedal").timestamps
        assert len(dyno) == rep.rows and np.allclose(np.diff(t), 0.001, rtol=0, atol=1e-12)
        assert dyno[0] == 300.0 and dyno[-1] == 0.0
        assert pedal[1001] == 0.0 and em[1001] == 0.0 and em[999] == 80.0
        assert mdf.get("clutch_open").samples[1001] == 1.0
        kinds = {(e.name, e.comment.split(" ")[0]) for e in mdf.events}
        assert ("alarm", "ice_speed_rad_s") in kinds and ("param", "em_torque_cmd_nm") in kinds
        assert any(e.name == "state" and "aborted" in e.comment for e in mdf.events)
