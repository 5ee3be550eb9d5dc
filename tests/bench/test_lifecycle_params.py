"""Lifecycle (commands only while ACTIVE), command validation, ICE-ECU parameter writes."""

from __future__ import annotations

import math

import pytest

from realtime_worker.bench.can_bench import CanBench
from realtime_worker.bench.config import BenchLinkConfig, WatchdogConfig
from realtime_worker.bench.interface import (
    BenchCommandError,
    BenchStateError,
    InterfaceState,
    ParamAck,
    ParamReason,
)
from realtime_worker.contract.ecu_params import EcuParam
from tests.bench.conftest import Rig, cmd


def test_write_refused_unless_active(rig: Rig) -> None:
    fresh = CanBench()
    with pytest.raises(BenchStateError, match="UNCONFIGURED"):
        fresh.write(0.0, cmd(1000, 0.0))
    with pytest.raises(BenchStateError):
        fresh.read(0.0)
    bench = rig.bench
    assert bench.state is InterfaceState.INACTIVE
    with pytest.raises(BenchStateError, match="write\\(\\) refused: interface is INACTIVE"):
        bench.write(0.0, cmd(1000, 0.0))
    with pytest.raises(BenchStateError, match="write_param"):
        bench.write_param(EcuParam.LAMBDA_TARGET, 1.0)
    with pytest.raises(BenchStateError, match="deactivate"):
        bench.deactivate(True)
    rig.run(0.05, None)  # reading while inactive is allowed
    assert rig.virtual.last_cmd_s is None, "no command frame may reach the bench"
    bench.activate()
    with pytest.raises(BenchStateError, match="activate"):
        bench.activate()
    with pytest.raises(BenchStateError, match="configure"):
        bench.configure(rig.config)
    rig.step(cmd(1000, 0.0))
    assert rig.virtual.last_cmd_s is not None
    bench.deactivate(success=False)
    rig.step(None)  # the bench receives the one SAFE_STOP frame deactivate() sends
    last = rig.virtual.last_cmd_s
    assert rig.virtual.mode.name == "SAFE_STOP"
    with pytest.raises(BenchStateError):
        bench.write(rig.t_s, cmd(1000, 0.0))
    rig.run(0.01, None)
    assert rig.virtual.last_cmd_s == last


def test_shutdown_from_active_sends_the_safe_stop(rig: Rig) -> None:
    rig.bench.activate()
    rig.run(0.3, cmd(1500, 0.2))
    rig.bench.shutdown()
    assert rig.bench.state is InterfaceState.UNCONFIGURED
    rig.virtual.service(rig.t_s, 0.001)
    assert rig.virtual.mode.name == "SAFE_STOP"
    rig.bench.shutdown()  # idempotent


@pytest.mark.parametrize(
    ("rpm", "pedal", "match"),
    [(1000, math.nan, "pedal_0_1=nan"), (1000, 1.01, "pedal_0_1=1.01"),
     (-1, 0.0, "dyno_speed_rad_s"), (10_001, 0.0, "dyno_speed_rad_s"),
     (math.nan, 0.0, "dyno_speed_rad_s=nan")],
)
def test_bad_commands_are_refused(rig: Rig, rpm: float, pedal: float, match: str) -> None:
    rig.bench.activate()
    with pytest.raises(BenchCommandError, match=match):
        rig.bench.write(0.0, cmd(rpm, pedal))


def test_config_rejects_unknown_keys_and_frames() -> None:
    with pytest.raises(ValueError, match="extra"):
        BenchLinkConfig.model_validate({"interface": "virtual", "chanel": "x"})
    with pytest.raises(ValueError, match="interface"):
        BenchLinkConfig.model_validate({"interface": "udp_multicast"})
    bad = BenchLinkConfig(channel="cfg-bad", watchdog=WatchdogConfig(
        frame_timeouts_s={"BENCH_NOPE": 0.1}))
    bench = CanBench()
    with pytest.raises(ValueError, match="BENCH_NOPE"):
        bench.configure(bad)
    assert bench.state is InterfaceState.ERROR


def _ack(rig: Rig, seq: int) -> ParamAck:
    found: list[ParamAck] = []

    def got(_m: object) -> bool:
        found.extend(a for a in rig.bench.pop_acks() if a.seq == seq)
        return bool(found)

    assert rig.run_until(got, cmd(2000, 0.3), deadline_s=0.3), f"no ack for seq {seq}"
    return found[0]


def test_param_write_accepted_takes_effect(active_rig: Rig) -> None:
    rig = active_rig
    seq = rig.bench.write_param(EcuParam.LAMBDA_TARGET, 0.95)
    ack = _ack(rig, seq)
    assert ack.accepted and ack.reason is ParamReason.NONE
    assert ack.param_id == EcuParam.LAMBDA_TARGET and ack.value == pytest.approx(0.95)
    m = rig.run(1.5, cmd(2000, 0.3))  # the lambda probe follows (tau 0.15 s)
    assert m.lambda_ == pytest.approx(0.95, abs=0.005)


@pytest.mark.parametrize(
    ("param", "value", "reason", "in_force"),
    [(EcuParam.LAMBDA_TARGET, 1.5, ParamReason.ABOVE_MAX, 1.0),
     (EcuParam.IGNITION_OFFSET_DEG, -20.0, ParamReason.BELOW_MIN, 0.0),
     (77, 1.0, ParamReason.UNKNOWN_PARAM, 0.0),
     (EcuParam.REV_LIMIT_RPM, 6000.0, ParamReason.NOT_WRITABLE_IN_STATE, 6500.0)],
)
def test_param_write_refused_with_reason(
    active_rig: Rig, param: int, value: float, reason: ParamReason, in_force: float
) -> None:
    seq = active_rig.bench.write_param(param, value)
    ack = _ack(active_rig, seq)
    assert not ack.accepted and ack.reason is reason
    assert ack.value == pytest.approx(in_force)


def test_param_write_times_out_when_the_bench_is_silent(active_rig: Rig) -> None:
    rig = active_rig
    rig.virtual.faults.drop_frames.add("BENCH_PARAM_ACK")
    seq = rig.bench.write_param(EcuParam.IDLE_SPEED_TARGET_RPM, 850.0)
    ack = _ack(rig, seq)
    assert not ack.accepted and ack.reason is ParamReason.TIMEOUT
    assert rig.t_s >= rig.config.param_ack_timeout_s
    assert rig.virtual.ecu.values[EcuParam.IDLE_SPEED_TARGET_RPM] == 850.0  # it did arrive


def test_write_param_input_errors(active_rig: Rig) -> None:
    with pytest.raises(BenchCommandError, match="not finite"):
        active_rig.bench.write_param(EcuParam.LAMBDA_TARGET, math.inf)
    with pytest.raises(BenchCommandError, match="outside 1..254"):
        active_rig.bench.write_param(0, 1.0)


def test_reconfigure_moves_to_the_new_channel(rig: Rig) -> None:
    from realtime_worker.bench.virtual_bench import VirtualBench

    other = VirtualBench(rig.config.channel + "-other")
    try:
        rig.bench.configure(BenchLinkConfig(channel=rig.config.channel + "-other"))
        rig.bench.activate()
        rig.bench.write(0.0, cmd(1000, 0.0))
        other.service(0.0, 0.001)
        rig.virtual.service(0.0, 0.001)
        assert other.last_cmd_s == 0.0 and rig.virtual.last_cmd_s is None
    finally:
        other.shutdown()
