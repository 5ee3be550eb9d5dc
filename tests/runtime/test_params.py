"""Parameter store: atomic batches, frozen vs live, bounds and types, events per edit."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from realtime_worker.contract import ParamType
from realtime_worker.setup.param_store import ParamDef, ParamGroup, ParamStore

DEFS = [
    ParamDef(name="soc_target", type=ParamType.FLOAT, unit="1", lo=0.3, hi=0.8, default=0.6,
             live=True, group=ParamGroup.HEV_ECU),
    ParamDef(name="kp_driver", type=ParamType.FLOAT, lo=0.0, hi=10.0, default=1.0, live=True,
             group=ParamGroup.DRIVER),
    ParamDef(name="idle_speed_rad_s", type=ParamType.FLOAT, unit="rad/s", lo=50, hi=150,
             default=84.0, live=True, group=ParamGroup.ICE_ECU),
    ParamDef(name="n_gears", type=ParamType.INT, lo=1, hi=10, default=6, live=False,
             group=ParamGroup.HEV_ECU),
    ParamDef(name="ev_mode", type=ParamType.BOOL, default=False, live=True,
             group=ParamGroup.HEV_ECU),
    ParamDef(name="strategy", type=ParamType.ENUM, choices=("rule", "ecms"), default="rule",
             live=False, group=ParamGroup.HEV_ECU),
]


def test_batch_applies_at_boundary_with_ack_and_events() -> None:
    ps = ParamStore(DEFS)
    r = ps.submit({"soc_target": 0.5, "idle_speed_rad_s": 90}, run_active=True)
    assert r.ok and r.batch_id == 1
    assert ps.get("soc_target") == 0.6  # not yet: only at the step boundary
    (ack,) = ps.apply_pending(t_s=12.345, run_active=True)
    assert ack.applied and ack.t_s == 12.345
    assert ps.get("soc_target") == 0.5 and ps.get("idle_speed_rad_s") == 90.0
    assert ack.ice_ecu == {"idle_speed_rad_s": 90.0}
    texts = [e[2] for e in ps.events]
    assert any("soc_target 0.6 -> 0.5" in t for t in texts) and len(texts) == 2
    assert ps.apply_pending(13.0, True) == ()


def test_one_bad_edit_refuses_whole_batch_with_reasons() -> None:
    ps = ParamStore(DEFS)
    r = ps.submit({"soc_target": 0.5, "kp_driver": 99.0, "nope": 1, "ev_mode": 1},
                  run_active=True)
    assert not r.ok
    assert "above upper bound" in r.reasons["kp_driver"]
    assert r.reasons["nope"] == "unknown parameter"
    assert "expected bool" in r.reasons["ev_mode"]
    assert "soc_target" not in r.reasons
    assert not ps.has_pending() and ps.get("soc_target") == 0.6
    assert ps.events and ps.events[-1][1] == "param"


def test_frozen_refused_during_run_allowed_idle() -> None:
    ps = ParamStore(DEFS)
    r = ps.submit({"n_gears": 5}, run_active=True)
    assert not r.ok and "frozen" in r.reasons["n_gears"]
    assert ps.submit({"n_gears": 5, "strategy": "ecms"}, run_active=False).ok
    # a run started between submit and apply: refused at apply, nothing changes
    (ack,) = ps.apply_pending(0.0, run_active=True)
    assert not ack.applied and "frozen" in ack.reasons["n_gears"]
    assert ps.get("n_gears") == 6 and ps.get("strategy") == "rule"


def test_type_checks() -> None:
    ps = ParamStore(DEFS)
    reasons = ps.validate({"n_gears": 2.5, "strategy": "fuzzy", "soc_target": float("nan"),
                           "kp_driver": True}, run_active=False)
    assert set(reasons) == {"n_gears", "strategy", "soc_target", "kp_driver"}
    assert "one of" in reasons["strategy"]
    assert ps.validate({}, False) == {"*": "empty edit batch"}


def test_definition_errors() -> None:
    with pytest.raises(ValidationError, match="default invalid"):
        ParamDef(name="x", type=ParamType.FLOAT, lo=0, hi=1, default=2.0,
                 group=ParamGroup.DRIVER)
    with pytest.raises(ValidationError, match="needs choices"):
        ParamDef(name="x", type=ParamType.ENUM, default="a", group=ParamGroup.DRIVER)
    with pytest.raises(ValueError, match="duplicate"):
        ParamStore([DEFS[0], DEFS[0]])


def test_every_edit_has_a_structured_event_and_change() -> None:
    ps = ParamStore(DEFS)
    assert ps.submit({"soc_target": 0.5}, run_active=True).ok
    (ack,) = ps.apply_pending(3.0, run_active=True)
    assert [ch.data() for ch in ack.changes] == [
        {"name": "soc_target", "old": 0.6, "new": 0.5, "unit": "1", "accepted": True,
         "reason": ""}]
    t, kind, text, data = ps.events.popleft()
    assert (t, kind, data) == (3.0, "param", ack.changes[0].data())
    assert "soc_target 0.6 -> 0.5 1" in text
    # refused at submit: one event per edit, the valid one refused with the batch
    r = ps.submit({"soc_target": 0.4, "kp_driver": 99.0, "nope": 1}, run_active=True, t_s=4.0)
    got = {ch.name: ch.data() for ch in r.changes}
    assert got["kp_driver"]["old"] == 1.0 and got["kp_driver"]["new"] == 99.0
    assert not got["kp_driver"]["accepted"] and "above upper bound" in got["kp_driver"]["reason"]
    assert got["nope"]["old"] is None and got["nope"]["reason"] == "unknown parameter"
    assert got["soc_target"]["old"] == 0.5 and "batch was refused" in got["soc_target"]["reason"]
    events = [ps.events.popleft() for _ in range(3)]
    assert not ps.events
    assert {e[3]["name"] for e in events} == {"soc_target", "kp_driver", "nope"}
    assert all(e[2].startswith("refused ") and e[0] == 4.0 for e in events)
    # refused at apply (a run started in between): the attempted value and the reason
    assert ps.submit({"n_gears": 5}, run_active=False).ok
    (ack,) = ps.apply_pending(5.0, run_active=True)
    (ch,) = ack.changes
    assert (ch.old, ch.new, ch.accepted) == (6, 5, False) and "frozen" in ch.reason
    assert ps.events.popleft()[3] == ch.data()
