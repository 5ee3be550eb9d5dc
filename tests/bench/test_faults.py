"""Every fault injection of the VirtualBench raises the right alarm on the model side."""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

from realtime_worker.bench.interface import BenchFaultBit, BenchState
from realtime_worker.bench.virtual_bench import BenchFaults
from realtime_worker.bench.watchdog import AlarmCode, AlarmSeverity
from tests.bench.conftest import Rig, cmd

MECH, THERMAL = "BENCH_ICE_MECH", "BENCH_ICE_THERMAL"

CASES: dict[str, tuple[Callable[[BenchFaults], None], AlarmCode, str | None, str | None]] = {
    # silence: the frame heard longest ago goes stale first (MECH or a 10 ms one, by phase)
    "silence": (lambda f: setattr(f, "silence", True), AlarmCode.FRAME_TIMEOUT, None, None),
    "drop_thermal": (lambda f: f.drop_frames.add(THERMAL), AlarmCode.FRAME_TIMEOUT, THERMAL,
                     None),
    "corrupt_checksum": (lambda f: f.corrupt_checksum.add(MECH), AlarmCode.BAD_CHECKSUM, MECH,
                         None),
    "freeze_counter": (lambda f: f.freeze_counter.add(MECH), AlarmCode.COUNTER_STUCK, MECH,
                       None),
    "wrong_length": (lambda f: f.wrong_length.add(MECH), AlarmCode.WRONG_LENGTH, MECH, None),
    "overspeed": (lambda f: f.overrides.__setitem__((MECH, "IceSpeed"), 12000.0),
                  AlarmCode.IMPLAUSIBLE_VALUE, MECH, "IceSpeed"),
    "torque_out_of_range": (lambda f: f.overrides.__setitem__((MECH, "IceTorque"), -300.0),
                            AlarmCode.IMPLAUSIBLE_VALUE, MECH, "IceTorque"),
    "torque_nan": (lambda f: f.overrides.__setitem__((MECH, "IceTorque"), math.nan),
                   AlarmCode.VALUE_NOT_AVAILABLE, MECH, "IceTorque"),
    "coolant_nan": (lambda f: f.overrides.__setitem__((THERMAL, "CoolantTemp"), math.nan),
                    AlarmCode.VALUE_NOT_AVAILABLE, THERMAL, "CoolantTemp"),
    "bench_state_code": (lambda f: f.overrides.__setitem__(("BENCH_STATUS", "BenchState"), 7),
                         AlarmCode.IMPLAUSIBLE_VALUE, "BENCH_STATUS", "BenchState"),
    "emergency_stop": (lambda f: setattr(f, "emergency_stop", True), AlarmCode.BENCH_FAULT,
                       "BENCH_STATUS", None),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_fault_injection_raises_its_alarm_and_shuts_down(active_rig: Rig, case: str) -> None:
    rig = active_rig
    inject, code, frame, signal = CASES[case]
    inject(rig.virtual.faults)
    t_fault = rig.t_s
    assert rig.run_until(lambda m: m.shutdown_requested, cmd(2000, 0.2), deadline_s=0.1)
    m = rig.history[-1]
    if case == "bench_state_code":
        assert m.bench_state is BenchState.FAULT  # an unknown state code reads as FAULT
    assert not m.valid
    reason = rig.bench.watchdog.shutdown_reason
    assert reason is not None
    if frame is None:
        assert reason.frame is not None and reason.frame.startswith("BENCH_"), reason
        frame = reason.frame
    assert (reason.code, reason.frame, reason.signal) == (code, frame, signal), reason
    assert reason.severity is AlarmSeverity.SHUTDOWN
    if code is AlarmCode.FRAME_TIMEOUT:
        # 20 ms after the last frame + 1 step; that frame came up to one frame cycle (1 ms
        # mechanical, 10 ms thermal) before the fault, depending on the phase of the fault
        cycle = rig.virtual.codec.frames[frame].cycle_s or 0.0
        d = reason.t_s - t_fault
        assert 0.021 - cycle - 0.0025 <= d <= 0.021 + 0.0025, (d, cycle)
    events = rig.bench.pop_alarms()
    assert events[0].severity is AlarmSeverity.WARNING or code is AlarmCode.BENCH_FAULT
    assert any(e is reason for e in events)


def test_single_corrupt_frame_is_only_a_warning(active_rig: Rig) -> None:
    rig = active_rig
    rig.virtual.faults.corrupt_checksum.add(MECH)
    rig.step(cmd(2000, 0.2))
    rig.virtual.faults.corrupt_checksum.clear()
    m = rig.run(0.05, cmd(2000, 0.2))
    assert not m.shutdown_requested and m.valid
    events = rig.bench.pop_alarms()
    # the corrupt frame used up a counter value, so the next good one shows a jump
    assert [(e.code, e.severity) for e in events] == [
        (AlarmCode.BAD_CHECKSUM, AlarmSeverity.WARNING),
        (AlarmCode.COUNTER_JUMP, AlarmSeverity.WARNING)]
    assert not rig.bench.watchdog.active()  # healed by the good frames after it


def test_unknown_frames_on_the_bus_warn_only(active_rig: Rig) -> None:
    rig = active_rig
    for _ in range(20):
        rig.virtual.send_raw(0x555, bytes(8))
        rig.virtual.send_raw(0x200, bytes(8), extended=True)  # our id, but 29-bit
        m = rig.step(cmd(2000, 0.2))
    assert m.valid and not m.shutdown_requested
    assert {(a.code, a.frame) for a in rig.bench.watchdog.active()} == {
        (AlarmCode.UNKNOWN_FRAME, "0x555"), (AlarmCode.UNKNOWN_FRAME, "0x80000200")}


def test_model_silence_makes_the_bench_stop_by_itself(active_rig: Rig) -> None:
    rig = active_rig
    rig.run(0.5, cmd(2000, 0.5))
    # the loop keeps reading but the model stops writing (a hung model step)
    assert rig.run_until(lambda m: m.bench_fault_bits != 0, None, deadline_s=0.2)
    m = rig.history[-1]
    assert m.bench_fault_bits >> BenchFaultBit.MODEL_CMD_TIMEOUT & 1
    assert m.shutdown_requested
    reason = rig.bench.watchdog.shutdown_reason
    assert reason is not None and reason.code is AlarmCode.BENCH_FAULT
    assert "MODEL_CMD_TIMEOUT" in reason.detail
    assert rig.run_until(lambda m: m.speed_rad_s < 1.0, None, deadline_s=2.0)
    assert rig.history[-1].bench_state is BenchState.SAFE_STOP
    assert not rig.history[-1].ice_running


def test_send_errors_alarm_instead_of_crashing() -> None:
    import can

    from realtime_worker.bench.can_bench import CanBench
    from realtime_worker.bench.config import BenchLinkConfig

    channel = "tx-error-test"
    # a receiver that never reads, with room for one frame: the next sends fail
    stuck = can.Bus(interface="virtual", channel=channel, ignore_config=True, rx_queue_size=1)
    bench = CanBench()
    try:
        bench.configure(BenchLinkConfig(channel=channel))
        bench.activate()
        for k in range(5):
            bench.write(k * 0.001, cmd(1000, 0.0))
        assert bench.tx_errors >= 3
        reason = bench.watchdog.shutdown_reason
        assert reason is not None and reason.code is AlarmCode.TX_ERROR
        assert reason.frame in ("MODEL_CMD", "MODEL_HEARTBEAT")
    finally:
        bench.shutdown()
        stuck.shutdown()


def test_real_overspeed_trips_the_dyno(active_rig: Rig) -> None:
    rig = active_rig
    # put the shaft physically above 10,000 rpm * 1.02 (as after a coupling failure)
    rig.virtual.dyno.speed_rad_s = 10_300.0 * 3.141592653589793 / 30.0
    assert rig.run_until(lambda m: m.shutdown_requested, cmd(2000, 0.0), deadline_s=0.05)
    reason = rig.bench.watchdog.shutdown_reason
    assert reason is not None
    # the measured 10,300 rpm is itself implausible; the bench's trip follows with its bit
    assert reason.code in (AlarmCode.IMPLAUSIBLE_VALUE, AlarmCode.BENCH_FAULT)
    if reason.code is AlarmCode.IMPLAUSIBLE_VALUE:
        assert reason.signal == "IceSpeed"
        assert float(reason.detail.split("=")[1]) > 10_200.0  # the measured value, in rpm
    assert rig.run_until(lambda m: m.bench_fault_bits >> BenchFaultBit.DYNO_OVERSPEED & 1,
                         cmd(2000, 0.0), deadline_s=0.05)
    m = rig.history[-1]
    assert m.bench_state is BenchState.FAULT and not m.dyno_ready
    assert any(a.code is AlarmCode.BENCH_FAULT and "DYNO_OVERSPEED" in a.detail
               for a in rig.bench.watchdog.active())
