"""Live parameters: declared definitions, atomic validated edit batches, applied between steps.

Boundary: no I/O, no clocks (time comes in as ``t_s``). The control path (an RPC thread)
calls :meth:`ParamStore.submit`; the loop calls :meth:`ParamStore.apply_pending` at a step
boundary, so a step never sees a half-applied batch (while no loop runs, the worker calls
``apply_pending`` from its control thread right after ``submit``). Hand-over is a
``collections.deque``, whose append/popleft are atomic in CPython: no lock on the hot path.

A batch is all or nothing: one bad edit refuses the whole batch with a reason per parameter,
as does a batch that, with the values in force and the queued batches, breaks a cross-field
rule (``contract.param_order_problems``: the SOC hysteresis' on below off, off below the SOC
target).
Frozen parameters (``live=False``, PyBaMM's non-``[input]`` parameters) change only while no
run is active; this is checked at submit *and* again at apply, because a run may have started
in between. Every applied or refused edit produces one event per parameter,
``(t_s, "param", text, data)`` with ``data = ParamChange.data()``: name, old (the value in
force, None for an unknown name), new (the applied or the attempted value), unit, accepted
and reason (why it was refused; '' when accepted). The text repeats them for the MDF4
recording, whose event blocks hold text only. The same records go back to the caller
(``SubmitResult.changes``, ``Ack.changes``) so an audit trail can store the worker's own old
and new values instead of reading them separately (which races with other edits).
"""

from __future__ import annotations

import enum
import itertools
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel, ConfigDict, model_validator

from realtime_worker.contract.payloads import ParamType, param_order_problems, param_value_problem

EventTuple = tuple[float, str, str, dict[str, Any]]  # (t_s, kind, text, data)
Value = float | int | bool | str


class ParamGroup(enum.Enum):
    HEV_ECU = "hev_ecu"  # strategy parameters, applied in the model
    DRIVER = "driver"  # driver model gains
    ICE_ECU = "ice_ecu"  # sent to the engine ECU over CAN by the worker


class ParamDef(BaseModel):
    """One parameter's declaration (from config); validated once, then read-only."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    type: ParamType
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()
    default: Value
    live: bool = False  # may change during a run
    group: ParamGroup
    description: str = ""

    @model_validator(mode="after")
    def _consistent(self) -> ParamDef:
        if self.type is ParamType.ENUM and not self.choices:
            raise ValueError(f"enum parameter {self.name!r} needs choices")
        if self.type is not ParamType.ENUM and self.choices:
            raise ValueError(f"parameter {self.name!r}: choices only for enum parameters")
        if self.lo is not None and self.hi is not None and self.lo > self.hi:
            raise ValueError(f"parameter {self.name!r}: lo {self.lo} > hi {self.hi}")
        err = check_value(self, self.default)
        if err:
            raise ValueError(f"parameter {self.name!r}: default invalid: {err}")
        return self


def check_value(d: ParamDef, v: Any) -> str:
    """'' if ``v`` is a valid value for ``d``, else the reason (the contract's rule, which
    the backend applies too before it asks the worker)."""
    return param_value_problem(d.type.value, d.lo, d.hi, d.unit, d.choices, v)


@dataclass(frozen=True, slots=True)
class ParamChange:
    """The outcome of one parameter edit, as the worker saw it at that moment."""

    name: str
    old: Value | None  # in force before the edit; None for an unknown parameter
    new: Any  # applied (accepted) or attempted (refused)
    unit: str
    accepted: bool
    reason: str  # '' when accepted

    def data(self) -> dict[str, Any]:
        """msgpack-able payload of the param event and of the set_params reply."""
        return {"name": self.name, "old": self.old, "new": _plain(self.new), "unit": self.unit,
                "accepted": self.accepted, "reason": self.reason}

    def text(self, batch_id: int = 0) -> str:
        unit = f" {self.unit}" if self.unit else ""
        edit = f"{self.name} {self.old!r} -> {self.new!r}{unit}"
        if self.accepted:
            return edit + (f" (batch {batch_id})" if batch_id else "")
        return f"refused {edit}: {self.reason}"


@dataclass(frozen=True, slots=True)
class SubmitResult:
    ok: bool
    batch_id: int  # 0 when refused
    reasons: Mapping[str, str]  # per parameter; empty when ok
    changes: tuple[ParamChange, ...] = ()  # refused: one per edit of the batch


@dataclass(frozen=True, slots=True)
class Ack:
    """Outcome of one batch at the step boundary where it was applied (or refused)."""

    batch_id: int
    applied: bool
    t_s: float
    values: Mapping[str, Value]  # the new values (applied) or the requested ones (refused)
    reasons: Mapping[str, str]
    ice_ecu: Mapping[str, Value]  # subset the worker must send to the ICE-ECU over CAN
    changes: tuple[ParamChange, ...] = ()  # one per edit: old/new, accepted or why not


@dataclass(frozen=True, slots=True)
class _Batch:
    batch_id: int
    edits: Mapping[str, Value]


class ParamStore:
    """Current parameter values plus the queue of validated edit batches."""

    def __init__(self, defs: Sequence[ParamDef]) -> None:
        names = [d.name for d in defs]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"duplicate parameter names: {dup}")
        self.defs: dict[str, ParamDef] = {d.name: d for d in defs}
        self._values: dict[str, Value] = {d.name: _coerce(d, d.default) for d in defs}
        self._pending: deque[_Batch] = deque()
        self._ids = itertools.count(1)
        self.events: deque[EventTuple] = deque()  # drained by the worker

    def values(self) -> dict[str, Value]:
        """A copy: the caller may keep it, the store may change after the next boundary."""
        return dict(self._values)

    def get(self, name: str) -> Value:
        return self._values[name]

    def revert(self, name: str, value: Any) -> None:
        """Put back the value a device refused after the edit was applied here (an ICE-ECU
        answer over CAN): the store must show what is in force. No event: the refusal is
        the event."""
        self._values[name] = _coerce(self.defs[name], value)

    def validate(self, edits: Mapping[str, Any], run_active: bool) -> dict[str, str]:
        reasons: dict[str, str] = {}
        if not edits:
            reasons["*"] = "empty edit batch"
        for name, v in edits.items():
            d = self.defs.get(name)
            if d is None:
                reasons[name] = "unknown parameter"
                continue
            if run_active and not d.live:
                reasons[name] = "frozen during a run (live=false); edit it while idle"
                continue
            err = check_value(d, v)
            if err:
                reasons[name] = err
        if not reasons:
            merged: dict[str, Any] = dict(self._values)
            for batch in tuple(self._pending):  # one C call: the loop may pop meanwhile
                merged.update(batch.edits)
            merged.update(edits)
            reasons.update(param_order_problems(merged, edits))
        return reasons

    def submit(self, edits: Mapping[str, Any], run_active: bool, t_s: float = 0.0
               ) -> SubmitResult:
        """Validates the whole batch; queues it only if every edit is valid."""
        reasons = self.validate(edits, run_active)
        if reasons:
            changes = self._refused(edits, reasons, t_s)
            return SubmitResult(False, 0, reasons, changes)
        batch = _Batch(next(self._ids), {n: _coerce(self.defs[n], v) for n, v in edits.items()})
        self._pending.append(batch)
        return SubmitResult(True, batch.batch_id, {})

    def has_pending(self) -> bool:
        return bool(self._pending)

    def apply_pending(self, t_s: float, run_active: bool) -> tuple[Ack, ...]:
        """Called by the loop between steps. Cheap when nothing is queued."""
        if not self._pending:
            return ()
        acks: list[Ack] = []
        while self._pending:
            b = self._pending.popleft()
            reasons = self.validate(b.edits, run_active)  # a run may have started since
            if reasons:
                changes = self._refused(b.edits, reasons, t_s)
                acks.append(Ack(b.batch_id, False, t_s, b.edits, reasons, {}, changes))
                continue
            changes = tuple(ParamChange(n, self._values[n], v, self.defs[n].unit, True, "")
                            for n, v in b.edits.items())
            self._values.update(b.edits)
            for ch in changes:
                self.events.append((t_s, "param", ch.text(b.batch_id), ch.data()))
            ice = {n: v for n, v in b.edits.items()
                   if self.defs[n].group is ParamGroup.ICE_ECU}
            acks.append(Ack(b.batch_id, True, t_s, b.edits, {}, ice, changes))
        return tuple(acks)

    def _refused(self, edits: Mapping[str, Any], reasons: Mapping[str, str], t_s: float
                 ) -> tuple[ParamChange, ...]:
        """One refused change (and event) per edit: an edit that was valid by itself is
        refused with the batch, and says so."""
        if not edits:
            edits = {"*": None}
        bad = ", ".join(sorted(reasons))
        changes = []
        for n, v in edits.items():
            d = self.defs.get(n)
            why = reasons.get(n) or f"not applied: the batch was refused ({bad})"
            ch = ParamChange(n, self._values.get(n), v, d.unit if d else "", False, why)
            self.events.append((t_s, "param", ch.text(), ch.data()))
            changes.append(ch)
        return tuple(changes)


def _plain(v: Any) -> Any:
    """Attempted values may be anything the contract let through; events carry plain data."""
    return v if v is None or isinstance(v, (bool, int, float, str)) else repr(v)


def _coerce(d: ParamDef, v: Any) -> Value:
    # An int given for a float parameter is stored as float: the model sees one type.
    if d.type is ParamType.FLOAT:
        return float(v)
    return v  # type: ignore[no-any-return]
