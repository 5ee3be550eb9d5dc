"""Building one run from a start request, and ending it (recording, run.json).

Boundary: runs on the worker's control thread, never inside a step: loading the vehicle and
the cycle, creating the Simulation, parameter store, limit monitor and recorder; after the
loop: closing the journal, MDF4 finalisation and run.json. Errors in a start request raise
``ValueError`` with a message naming the problem, before anything was created on disk.

The run is the start request's RunSpec (realtime_worker/contract/runspec.py): a library cycle
by name, or the request's ``cycle_file`` for a cycle the library does not hold, either sliced
as the spec's cycle says.
"""

from __future__ import annotations

import json
import secrets
import time
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from realtime_worker import contract as c
from realtime_worker.bench_config import BenchConfig
from realtime_worker.config import (
    VEHICLES_DIR,
    VehicleConfigError,
    load_vehicle,
    read_vehicle,
    vehicle_path,
)
from realtime_worker.cycles_io import resolve_cycle
from realtime_worker.ice_setup import FmuLink, build_simulation, check_fmu_realtime, ice_choice
from realtime_worker.limits import LimitMonitor
from realtime_worker.loop import Loop, LoopStatsSnapshot, Mode
from realtime_worker.mapfiles import MapFileError
from realtime_worker.model.cycles import Cycle, CycleError
from realtime_worker.model.params import VehicleParams
from realtime_worker.model.results import RunSummary, completion_pct
from realtime_worker.model.simulation import Simulation
from realtime_worker.params import Ack, ParamStore
from realtime_worker.recorder import FinaliseReport, Recorder, run_dir_for, write_run_json
from realtime_worker.run_parts import (
    ALL_CHANNELS,
    apply_to_model,
    edited_params,
    param_defs,
    results,
)
from realtime_worker.supervisor import RunState
from realtime_worker.transport import PendingCommand

_MODES = {c.Pace.REALTIME: Mode.REALTIME, c.Pace.ACCELERATED: Mode.ACCELERATED,
          c.Pace.OFFLINE: Mode.OFFLINE}


@dataclass(slots=True)
class SetWait:
    """A set_params request waiting for ICE-ECU acknowledges over CAN."""

    cmd: PendingCommand
    accepted: dict[str, Any] = field(default_factory=dict)
    refused: dict[str, str] = field(default_factory=dict)
    waiting: dict[int, str] = field(default_factory=dict)  # request seq -> parameter
    changes: dict[str, dict[str, Any]] = field(default_factory=dict)  # name -> ParamChange.data()


@dataclass(slots=True, eq=False)
class RunCtx:
    """Everything one run owns; mutated only by the control thread."""

    run_id: str
    run_dir: Path
    cycle_arg: str
    args: c.StartArgs
    sim: Simulation
    acc: RunSummary
    recorder: Recorder
    store: ParamStore
    defs: list[Any]
    limits: LimitMonitor
    mode: Mode
    factor: float
    bench_source: bool
    max_dyno: float
    meta: dict[str, Any]
    trace: array[int] = field(default_factory=lambda: array("q"))
    loop: Loop | None = None
    tb0: float = 0.0
    wall0: float = 0.0
    link_up: bool = False
    last_dyno: float = 0.0
    last_enable: bool = False
    dyno_override: float | None = None
    model_error: str = ""
    overflow_sent: bool = False
    shutdown_sent: bool = False
    bench_fuel_kg: float = 0.0
    end_state: RunState | None = None
    end_reason: str = ""
    last_state: RunState = RunState.RUNNING
    paused_at: float | None = None  # loop clock (s) when the current pause began
    last_mode: float = 0.0
    bench_alarms: int = 0
    ecu_seq: dict[int, str] = field(default_factory=dict)
    set_waits: list[SetWait] = field(default_factory=list)
    # Recorder back-pressure (offline/accelerated only): the step waits for the writer above
    # half the queue instead of overflowing; off for the rest of the run once a wait failed.
    backpressure: bool = False
    fmu_link: FmuLink | None = None  # ice_model fmu: step it before every sim.step()
    # The live edits in force during the run, in model time: {t_s, name, old, new}; an edit
    # the ICE-ECU refused over CAN is undone by an entry back to the old value.
    param_changes: list[dict[str, Any]] = field(default_factory=list)

    def note_param_event(self, t_s: float, data: dict[str, Any]) -> None:
        """A param event of this run (``ParamChange.data()``, or an ICE-ECU answer with
        ``via``): keeps the edits that changed a value in force."""
        name, old, new = data.get("name"), data.get("old"), data.get("new")
        if old is None:  # an unknown name, or the calibration written at run start
            return
        if "via" not in data:
            if data.get("accepted"):
                self.param_changes.append({"t_s": t_s, "name": name, "old": old, "new": new})
        elif not data.get("accepted"):
            self.param_changes.append({"t_s": t_s, "name": name, "old": new, "new": old,
                                       "reason": data.get("reason", "")})

    def loop_clock_s(self) -> float:
        assert self.loop is not None
        return self.loop.clock.now_ns() * 1e-9

    def finish(self, snap: LoopStatsSnapshot, wall_s: float, params: dict[str, Any],
               state: RunState) -> FinaliseReport:
        """Journal -> MDF4, then run.json with the results (after the loop ended)."""
        fmu_cost: dict[str, Any] | None = None
        if self.fmu_link is not None:  # first: the FMU's files go even if finalising fails
            link, self.fmu_link = self.fmu_link, None
            fmu_cost = dict(link.cost())
            try:
                link.close()
            except Exception as exc:  # noqa: BLE001 - a failing FMU teardown loses no data
                fmu_cost["close_error"] = f"{type(exc).__name__}: {exc}"
        self.recorder.close()
        report = self.recorder.finalise()
        summary = self.acc.finish(self.sim, wall_s)
        extra = {
            "ice_source": self.args.spec.ice_source.value, "pace": self.args.spec.pace.value,
            "speed_factor": self.factor, "state": state.value, "reason": self.end_reason,
            "recording": recording_info(report),
            "recorder": {"overflowed": self.recorder.overflowed, "fault": self.recorder.fault,
                         "max_queue": self.recorder.stats.max_queue,
                         "backpressure_waits": self.recorder.stats.waits,
                         "backpressure_wait_s": self.recorder.stats.wait_s},
            "fmu_step": fmu_cost,  # FMU round trip per step (ice_model fmu), else None
            "param_changes": self.param_changes,
        }
        data = dict(self.meta, state=state.value, reason=self.end_reason, parameters=params,
                    ended_wall_s=time.time(),
                    results=results(summary, snap, self.bench_fuel_kg, extra))
        write_run_json(self.run_dir, data)
        return report


_VEHICLES: dict[Path, tuple[float, VehicleParams]] = {}


def cached_vehicle(path: Path) -> VehicleParams:
    """Vehicles are read once (0.3-0.7 s each with their maps) and again only when the file
    changed, so a start request is answered well within the backend's rpc timeout."""
    mtime = path.stat().st_mtime
    hit = _VEHICLES.get(path)
    if hit is not None and hit[0] == mtime:
        return hit[1]
    vp = load_vehicle(path)
    _VEHICLES[path] = (mtime, vp)
    return vp


def preload_vehicles() -> list[str]:
    """Load every configs/vehicles/*.yaml at worker start; returns the problems found."""
    problems = []
    for p in sorted(VEHICLES_DIR.glob("*.yaml")):
        try:
            cached_vehicle(p)
        except (VehicleConfigError, MapFileError, OSError) as exc:
            problems.append(f"{p.name}: {exc}")
    return problems


def build_run(cfg: BenchConfig, args: c.StartArgs, runs_dir: Path, store: ParamStore,
              overrides: dict[str, Any]) -> RunCtx:
    """Everything for a run; raises ValueError (nothing written) on a bad request."""
    spec = args.spec
    bench_source = spec.ice_source is c.IceSource.BENCH
    try:
        vpath = vehicle_path(spec.vehicle)
        vp = cached_vehicle(vpath)
        cycle = resolve_cycle(spec.cycle_name, spec.cycle_slice, args.cycle_file)
        # the vehicle's ICE choice unless the spec overrides it
        choice = ice_choice(read_vehicle(vpath), spec)
    except (VehicleConfigError, CycleError, MapFileError, OSError) as exc:
        raise ValueError(str(exc)) from None
    run_id = args.run_id or (f"{cfg.bench}-{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}"
                             f"-{secrets.token_hex(3)}")
    run_dir = run_dir_for(runs_dir, run_id)  # ValueError on a bad id
    if run_dir.exists():
        raise ValueError(f"run id {run_id!r} already used ({run_dir} exists)")
    dt = cfg.loop.dt_s
    try:
        # ice_model fmu: the FMU and its mapping are validated here (FmuMappingError is a
        # ValueError naming every problem), before anything is written; the worker's step
        # calls fmu_link.before_step() before every sim.step(), as the offline runner does
        sim, fmu_link = build_simulation(vp, cycle, dt, choice, bench=bench_source)
    except (VehicleConfigError, MapFileError) as exc:
        raise ValueError(str(exc)) from None
    if fmu_link is not None and spec.pace is c.Pace.REALTIME:
        try:  # a throw-away instance measures the step cost (~0.1-1 s): too slow is refused
            check_fmu_realtime(choice, dt)
        except BaseException:
            fmu_link.close()
            raise
    try:
        return _finish_build(cfg, args, run_dir, run_id, cycle, dt, sim, fmu_link, store,
                             overrides, bench_source)
    except BaseException:
        if fmu_link is not None:
            fmu_link.close()
        raise


def _finish_build(cfg: BenchConfig, args: c.StartArgs, run_dir: Path, run_id: str,
                  cycle: Cycle, dt: float, sim: Simulation, fmu_link: FmuLink | None,
                  store: ParamStore, overrides: dict[str, Any], bench_source: bool) -> RunCtx:
    defs = param_defs(sim)
    new_store = ParamStore(defs)
    carry = {n: v for n, v in overrides.items() if n in new_store.defs}
    for n, v in carry.items():  # one at a time: a value invalid for this vehicle is skipped
        if new_store.submit({n: v}, run_active=False).ok:
            new_store.apply_pending(0.0, run_active=False)
    spec = args.spec
    if spec.params:  # the spec's own values: all of them or no run
        res = new_store.submit(dict(spec.params), run_active=False)
        if not res.ok:
            raise ValueError("spec.params: " + "; ".join(f"{n}: {why}" for n, why
                                                         in sorted(res.reasons.items())))
        new_store.apply_pending(0.0, run_active=False)
    new_store.events.clear()
    params = new_store.values()  # the parameter set the run starts with
    apply_to_model(sim, new_store.defs, Ack(0, True, 0.0, params, {}, {}))
    # A vehicle without a traction battery (the conventional twin) records SOC as 0: limits
    # on battery channels do not apply to it (an SOC shutdown would end every run at t = 0).
    no_battery = sim.battery is None
    applied = [lc for lc in cfg.limits if not (no_battery and _battery_channel(lc.channel))]
    limits = LimitMonitor(applied, [ch.name for ch in ALL_CHANNELS])
    mode = _MODES[spec.pace]
    factor = spec.speed_factor if mode is Mode.ACCELERATED else 1.0
    meta = {"run_id": run_id, "bench": cfg.bench, "spec": spec.stored(), "cycle": spec.cycle,
            "cycle_name": cycle.name, "cycle_duration_s": cycle.duration_s,
            "vehicle": spec.vehicle, "ice_source": spec.ice_source.value,
            "ice_model": sim.ice_source.value, "pace": spec.pace.value, "speed_factor": factor,
            "dt_s": dt, "started_wall_s": time.time(),
            "params": params, "params_edited": edited_params(defs, params),
            "limits_not_applied": sorted({lc.channel for lc in cfg.limits} -
                                         {lc.channel for lc in applied}),
            "config": cfg.model_dump(mode="json")}
    rc = cfg.recorder
    recorder = Recorder(run_dir, ALL_CHANNELS, dt, metadata=meta, queue_rows=rc.queue_rows,
                        block_rows=rc.block_rows, fsync_interval_s=rc.fsync_interval_s)
    recorder.start()
    write_run_json(run_dir, dict(meta, state="running", parameters=params))
    return RunCtx(run_id=run_id, run_dir=run_dir, cycle_arg=spec.cycle, args=args, sim=sim,
                  acc=RunSummary(cycle, dt), recorder=recorder, store=new_store, defs=defs,
                  limits=limits, mode=mode, factor=factor, bench_source=bench_source,
                  max_dyno=cfg.link.max_dyno_speed_rad_s, meta=meta, fmu_link=fmu_link)


def _battery_channel(name: str) -> bool:
    return name == "soc" or name.startswith("battery_")


def mark_recovered(run_dir: Path, report: FinaliseReport | str) -> None:
    """run.json of a run whose worker died: aborted, with what the journal held."""
    path = run_dir / "run.json"
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        data = {"run_id": run_dir.name}
    if isinstance(report, str):
        data.update(state="aborted", reason=f"worker died; journal unreadable: {report}")
        data["results"] = {"recovered": False}
    else:
        data.update(state="aborted", reason="worker died; recording recovered from the journal")
        cycle_s = data.get("cycle_duration_s")
        data["results"] = {"recovered": True, "completion_pct": completion_pct(
            report.duration_s, float(cycle_s)) if isinstance(cycle_s, (int, float)) else None,
            "recording": recording_info(report)}
    write_run_json(run_dir, data)


def recording_info(report: FinaliseReport) -> dict[str, Any]:
    """run.json's ``recording``: what the MDF4 holds and whether the journal was kept (why)."""
    return {"rows": report.rows, "duration_s": report.duration_s, "events": report.events,
            "mdf": report.mdf_path.name, "dropped_bytes": report.dropped_bytes,
            "torn_reason": report.torn_reason, "finalise_s": report.seconds + report.verify_s,
            "journal_kept": report.journal_kept}
