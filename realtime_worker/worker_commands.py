"""Operator commands and test fault injection of the worker (a mixin of ``Worker``).

Boundary: runs on the worker's control thread only (the idle loop or the run loop's
between-steps hook claims the command from ``CommandMailbox``), never on a zenoh thread, except
``_on_fault_rpc`` which only queues. Every refusal carries the reason from the run state table
or the check that failed; a refused command changes nothing.

Parameters: an edit is validated and applied at a step boundary (``ParamStore``); strategy and
driver values go into the model at once, ICE-ECU values are written over CAN and the reply
waits for the ECU's acknowledge (or its timeout). Edits are kept for the worker's life and
carried into later runs (a calibration stays in force until changed); an edit back to the
vehicle's default ends that (a reset). Each run records the values it starts with and which
of them differ from the defaults (the start reply, run.json ``params``/``params_edited``).

The set_params reply is ``{"accepted": {name: value}, "refused": {name: reason},
"changes": {name: {name, old, new, unit, accepted, reason}}}``: ``changes`` holds the worker's
own old and new value of every edit (the audit trail stores these), updated by the ICE-ECU's
answer for ICE-ECU parameters. Every change is also a param event with the same data.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from realtime_worker import contract as c
from realtime_worker.bench.interface import InterfaceState
from realtime_worker.bench.virtual_bench import BenchFaults
from realtime_worker.run_parts import ECU_NAMES, apply_to_model
from realtime_worker.run_setup import RunCtx, SetWait, build_run
from realtime_worker.supervisor import TRANSITIONS, Command, RunState
from realtime_worker.transport import PendingCommand

if TYPE_CHECKING:
    from collections import deque

    from realtime_worker.bench.can_bench import CanBench
    from realtime_worker.bench.virtual_bench import VirtualBench
    from realtime_worker.bench_config import BenchConfig
    from realtime_worker.params import ParamDef, ParamStore
    from realtime_worker.supervisor import Supervisor
    from realtime_worker.transport import WorkerTransport

S = RunState
_NAN = float("nan")
_COMMANDS = {c.RpcMethod.PAUSE: Command.PAUSE, c.RpcMethod.RESUME: Command.RESUME,
             c.RpcMethod.STOP: Command.STOP, c.RpcMethod.ABORT: Command.ABORT,
             c.RpcMethod.RESET: Command.RESET}


class WorkerCommands:
    if TYPE_CHECKING:  # provided by Worker
        cfg: BenchConfig
        sup: Supervisor
        store: ParamStore
        defs: list[ParamDef]
        overrides: dict[str, Any]
        run: RunCtx | None
        last_run: RunCtx | None
        bench: CanBench
        virtual: VirtualBench | None
        transport: WorkerTransport
        runs_dir: Any
        _faults: deque[c.FaultKind]
        _shutdown: str
        _shown: RunState
        _pending_run: RunCtx | None

        def _sync_state(self) -> None: ...
        def _run_id(self) -> str | None: ...
        def _now(self) -> float: ...
        def _schema(self) -> c.Schema: ...
        def _drain_param_events(self) -> None: ...
        def _on_sup_event(self, ev: tuple[float, str, str] |
                          tuple[float, str, str, dict[str, Any]]) -> None: ...

    # ------------------------------------------------------------------ commands
    def _handle(self, pc: PendingCommand, t_s: float) -> None:
        req = pc.request
        m = req.method
        if m is c.RpcMethod.START:
            pc.complete(self._start(req, t_s))
        elif m is c.RpcMethod.GET_PARAMS:
            assert isinstance(req.args, c.GetParamsArgs)
            vals = self.store.values()
            names = req.args.names
            unknown = [n for n in names or () if n not in vals]
            if unknown:
                pc.complete(c.reply_error(c.ErrorCode.REFUSED, f"unknown parameters {unknown}"))
            else:
                pc.complete(c.reply_ok({"values": vals if names is None else
                                        {n: vals[n] for n in names}}))
        elif m is c.RpcMethod.SET_PARAMS:
            assert isinstance(req.args, c.SetParamsArgs)
            self._set_params(pc, dict(req.args.values))
        else:
            cmd = _COMMANDS[m]
            reason = req.args.reason if isinstance(req.args, c.StopArgs) else ""
            # the backend may already name the caller in the reason: say it once
            who = f" by {req.caller}" if req.caller and f"by {req.caller}" not in reason else ""
            res = self.sup.command(cmd, t_s, (reason or f"{cmd.value}") + who)
            if not res.ok:
                pc.complete(c.reply_error(c.ErrorCode.REFUSED, res.reason))
                return
            if cmd is Command.RESET and self.run is None:
                self._faults.append(c.FaultKind.CLEAR)
            self._sync_state()
            pc.complete(c.reply_ok({"state": self._shown.value, "run_id": self._run_id()}))

    def _start(self, req: c.RpcRequest, t_s: float) -> c.RpcReply:
        args = req.args
        assert isinstance(args, c.StartArgs)
        state = self.sup.state
        if self.run is not None or (state, Command.ARM) not in TRANSITIONS:
            allowed = ", ".join(x.value for x in self.sup.allowed()) or "none"
            return c.reply_error(c.ErrorCode.REFUSED, f"cannot start: run is {state.value} "
                                 f"(allowed: {allowed})")
        if self._shutdown:
            return c.reply_error(c.ErrorCode.REFUSED, "cannot start: worker is shutting down")
        if args.spec.pace not in self.cfg.allowed_paces():
            return c.reply_error(c.ErrorCode.REFUSED, f"cannot start: pace {args.spec.pace.value} "
                                 f"is refused on hardware bench {self.cfg.bench}; a real engine "
                                 "and dyno run in real time only")
        try:
            r = build_run(self.cfg, args, self.runs_dir, self.store, self.overrides)
        except ValueError as exc:  # bad vehicle, cycle, run id: nothing changed
            return c.reply_error(c.ErrorCode.REFUSED, f"cannot start: {exc}")
        self.defs = r.defs
        self.store = r.store
        self._faults.append(c.FaultKind.CLEAR)
        self._apply_faults()
        self.bench.activate()
        self.run = r  # the SafeStopTarget of the supervisor during the run
        self.sup.command(Command.ARM, 0.0, f"run {r.run_id}")
        res = self.sup.command(Command.START, 0.0, f"{args.spec.cycle} by {req.caller or '?'}")
        self.run = None
        if not res.ok:  # cannot happen after the ARM check; never leave the bench active
            self.bench.deactivate(success=False)
            return c.reply_error(c.ErrorCode.REFUSED, res.reason)
        for name, pid in ECU_NAMES.items():  # the calibration in force goes to the ECU
            seq = self.bench.write_param(pid.value, float(self.store.get(name)))
            r.ecu_seq[seq] = name
        self.transport.set_run_id(r.run_id)
        self.transport.set_schema(self._schema())
        self.last_run = r
        self._pending_run = r
        self._sync_state()
        # the parameter set the run starts with, and which of it differs from the defaults
        return c.reply_ok({"state": self.sup.state.value, "run_id": r.run_id,
                           "params": r.meta["params"], "params_edited": r.meta["params_edited"]})

    def _carry_overrides(self) -> None:
        """Re-apply the operator's earlier edits to a fresh idle store (after a run). Not new
        edits: no parameter events (they were audited when made); one info line says which
        values stay in force instead of the vehicle's defaults."""
        known = {n: v for n, v in self.overrides.items() if n in self.store.defs}
        if not known:
            return
        res = self.store.submit(known, False, self._now())
        if res.ok:
            self.store.apply_pending(self._now(), False)
        self.store.events.clear()
        kept = ", ".join(f"{n}={v:g}" if isinstance(v, float) else f"{n}={v}"
                         for n, v in sorted(known.items()))
        self._info(f"earlier edits stay in force for the next runs: {kept}"
                   if res.ok else f"earlier edits could not be re-applied: {dict(res.reasons)}")

    def _set_params(self, pc: PendingCommand, values: dict[str, Any]) -> None:
        r = self.run
        active = r is not None and self.sup.state in (S.RUNNING, S.PAUSED, S.ARMED)
        t = self._now()
        res = self.store.submit(values, active, t)
        if not res.ok:
            self._drain_param_events()
            pc.complete(c.reply_ok({"accepted": {}, "refused": dict(res.reasons),
                                    "changes": {ch.name: ch.data() for ch in res.changes}}))
            return
        acks = self.store.apply_pending(t, active)
        self._drain_param_events()
        accepted: dict[str, Any] = {}
        wait = SetWait(pc)
        for ack in acks:
            wait.changes.update({ch.name: ch.data() for ch in ack.changes})
            if not ack.applied:
                wait.refused.update(ack.reasons)
                continue
            if r is not None:
                apply_to_model(r.sim, self.store.defs, ack)
            for n, v in ack.values.items():
                if c.param_edited(self.store.defs[n].default, v):
                    self.overrides[n] = v
                else:  # back to the vehicle's default: nothing to carry into later runs
                    self.overrides.pop(n, None)
                if n in ack.ice_ecu and r is not None and \
                        self.bench.state is InterfaceState.ACTIVE:
                    seq = self.bench.write_param(ECU_NAMES[n].value, float(v))
                    r.ecu_seq[seq] = n
                    wait.waiting[seq] = n
                else:
                    accepted[n] = v
        wait.accepted = accepted
        self.transport.set_schema(self._schema())
        if wait.waiting and r is not None:
            r.set_waits.append(wait)
        else:
            pc.complete(c.reply_ok({"accepted": accepted, "refused": wait.refused,
                                    "changes": wait.changes}))

    def _on_ecu_acks(self, r: RunCtx, acks: list[Any]) -> None:
        for ack in acks:
            name = r.ecu_seq.pop(ack.seq, f"ecu_param_{ack.param_id}")
            verdict = "accepted" if ack.accepted else f"refused ({ack.reason.name})"
            w = next((w for w in r.set_waits if ack.seq in w.waiting), None)
            d = self.store.defs.get(name)
            edit = w.changes.get(name, {}) if w is not None else {}
            # the ECU's answer decides an ICE-ECU edit; a write that is no edit (the
            # calibration sent at run start) has no old value
            change = {"name": name, "old": edit.get("old"), "new": float(ack.value),
                      "unit": d.unit if d is not None else "", "accepted": bool(ack.accepted),
                      "reason": "" if ack.accepted
                      else f"ICE-ECU refused: {ack.reason.name.lower()}", "via": "ice_ecu_can"}
            self._on_sup_event((r.sim.t_s, "param",
                                f"ICE-ECU {name} = {ack.value:g} {verdict} over CAN", change))
            old = edit.get("old")
            if not ack.accepted and old is not None and name in self.store.defs:
                # the ECU keeps its old value: so must the store and the carried edits
                self.store.revert(name, old)
                if name in self.overrides and self.overrides[name] == edit.get("new"):
                    self.overrides[name] = old
            if w is None:
                continue
            del w.waiting[ack.seq]
            if name in w.changes:
                w.changes[name] = {k: v for k, v in change.items() if k != "via"}
            if ack.accepted:
                w.accepted[name] = ack.value
            else:
                w.refused[name] = f"ICE-ECU refused: {ack.reason.name.lower()}"
            if not w.waiting:
                r.set_waits.remove(w)
                w.cmd.complete(c.reply_ok({"accepted": w.accepted, "refused": w.refused,
                                           "changes": w.changes}))

    # ------------------------------------------------------------------ faults (tests)
    def _on_fault_rpc(self, fault: c.FaultKind) -> c.RpcReply:
        if not self.cfg.allow_fault_injection:
            return c.reply_error(c.ErrorCode.REFUSED, "fault injection is disabled: it needs "
                                 "allow_fault_injection: true in the bench config (tests only)")
        if self.virtual is None:
            return c.reply_error(c.ErrorCode.REFUSED, "fault injection needs the virtual bench")
        self._faults.append(fault)
        return c.reply_ok({"fault": fault.value, "queued": True})

    def _apply_faults(self) -> None:
        while self._faults:
            f = self._faults.popleft()
            v = self.virtual
            if v is None:
                continue
            if f is c.FaultKind.CLEAR:
                v.faults = BenchFaults()
            elif f is c.FaultKind.SILENCE:
                v.faults.silence = True
            elif f is c.FaultKind.CORRUPT_CHECKSUM:
                v.faults.corrupt_checksum.add("BENCH_ICE_MECH")
            elif f is c.FaultKind.OVERSPEED:
                v.faults.overrides[("BENCH_ICE_MECH", "IceSpeed")] = 8000.0
            elif f is c.FaultKind.NAN:
                v.faults.overrides[("BENCH_ICE_THERMAL", "CoolantTemp")] = _NAN
            elif f is c.FaultKind.RECORDER_STALL and self.run is not None:
                self.run.recorder.queue_rows = 0  # the real overflow path: push() refuses

