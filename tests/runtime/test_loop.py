"""Loop scheduling with a fake clock: exact model time, lateness and overrun accounting."""

from __future__ import annotations

import gc
import os

import pytest

from realtime_worker.contract import Pace
from realtime_worker.runtime.loop import (
    FakeClock,
    LatenessPolicy,
    Loop,
    LoopConfig,
    RealtimeConfig,
    setup_realtime,
    teardown_realtime,
)


class Recording:
    def __init__(self, clock: FakeClock | None = None, cost_ns: int = 0) -> None:
        self.calls: list[tuple[int, float, float]] = []
        self.clock = clock
        self.cost_ns = cost_ns
        self.cost_at: dict[int, int] = {}

    def __call__(self, k: int, t_s: float, period_s: float) -> None:
        self.calls.append((k, t_s, period_s))
        if self.clock is not None:
            self.clock.advance(self.cost_at.get(k, self.cost_ns))


def test_model_time_is_exact_and_every_step_runs() -> None:
    clock = FakeClock()
    step = Recording(clock, cost_ns=50_000)
    loop = Loop(step, LoopConfig(dt_s=0.001), clock=clock)
    snap = loop.run(max_steps=2000)
    assert [c[0] for c in step.calls] == list(range(2000))
    assert all(t == k * 0.001 for k, t, _ in step.calls)  # k*dt, no accumulated sum
    assert snap.cycles == 2000 and snap.model_time_s == pytest.approx(2.0)
    # measured period equals the pacing period when nothing is late
    assert all(p == pytest.approx(0.001) for _, _, p in step.calls[1:])
    assert snap.late_gt_100us == 0 and snap.overruns == 0
    assert snap.step_p50_us == pytest.approx(50.0)
    assert snap.lateness_hist[0] == 2000


def test_late_cycle_is_not_skipped_but_counted() -> None:
    clock = FakeClock()
    step = Recording(clock, cost_ns=10_000)
    step.cost_at[100] = 3_500_000  # a 3.5 ms step: the next deadlines are already past
    loop = Loop(step, LoopConfig(dt_s=0.001), clock=clock)
    snap = loop.run(max_steps=200)
    assert [c[0] for c in step.calls] == list(range(200))  # nothing skipped
    assert snap.overruns >= 1
    # cycles 101..103 start 2.50, 1.51, 0.52 ms late, then the loop has caught up
    assert snap.late_gt_1ms == 2
    assert snap.late_gt_100us == 3
    assert snap.lateness_hist[6] == 2 and snap.lateness_hist[5] == 1
    assert snap.max_late_us == pytest.approx(2500.0)
    assert snap.drift_ms == pytest.approx(0.0)


def test_injected_late_wakeup_lands_in_its_bin() -> None:
    clock = FakeClock()
    clock.wake_late_ns = {5: 150_000, 6: 40_000}
    loop = Loop(Recording(), LoopConfig(), clock=clock)
    snap = loop.run(max_steps=20)
    assert snap.lateness_hist[3] == 1  # <200 us
    assert snap.lateness_hist[1] == 1  # <50 us
    assert snap.late_gt_100us == 1


def test_accelerated_paces_k_times_faster() -> None:
    clock = FakeClock(start_ns=0)
    step = Recording()
    loop = Loop(step, LoopConfig(mode=Pace.ACCELERATED, speed_factor=4.0), clock=clock)
    snap = loop.run(max_steps=4001)
    assert clock.now_ns() == 1_000_000_000  # 4 s of model time in 1 s of wall time
    assert snap.model_time_s == pytest.approx(4.001)
    assert step.calls[-1][1] == pytest.approx(4.0)


def test_offline_does_not_wait() -> None:
    clock = FakeClock(start_ns=0)
    loop = Loop(Recording(), LoopConfig(mode=Pace.OFFLINE), clock=clock)
    loop.run(max_steps=1000)
    assert clock.now_ns() == 0 and clock.waits == 0


def test_request_stop_from_step_and_resume_keeps_k() -> None:
    clock = FakeClock()
    loop: Loop

    def step(k: int, t_s: float, period_s: float) -> None:
        if k == 9:
            loop.request_stop()

    loop = Loop(step, LoopConfig(), clock=clock)
    assert loop.run().cycles == 10
    loop.run(max_steps=5)
    assert loop.k == 15


def test_between_steps_runs_before_each_step() -> None:
    order: list[str] = []
    loop = Loop(lambda k, t, p: order.append(f"s{k}"), LoopConfig(mode=Pace.OFFLINE),
                between_steps=lambda k, t: order.append(f"b{k}"))
    loop.run(max_steps=2)
    assert order == ["b0", "s0", "b1", "s1"]


def test_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="dt_s"):
        LoopConfig(dt_s=0)
    with pytest.raises(ValueError, match="speed_factor"):
        LoopConfig(mode=Pace.REALTIME, speed_factor=2.0)


def test_realtime_setup_degrades_with_warnings_and_restores() -> None:
    before_aff = os.sched_getaffinity(0)
    before_pol = os.sched_getscheduler(0)
    cfg = RealtimeConfig(cpu_affinity=(9999,), sched_fifo=True, fifo_priority=1000,
                         lock_memory=False)
    s = setup_realtime(cfg)
    try:
        assert any("CPU affinity" in w for w in s.warnings)
        assert any("SCHED_FIFO" in w for w in s.warnings)
        assert not gc.isenabled()
    finally:
        teardown_realtime(s)
    assert gc.isenabled()
    assert os.sched_getaffinity(0) == before_aff
    assert os.sched_getscheduler(0) == before_pol
    gc.unfreeze()


def test_drift_is_reported_in_model_time() -> None:
    clock = FakeClock()
    step = Recording(clock, cost_ns=0)
    step.cost_at[9] = 2_000_000  # the last step's successor starts late
    loop = Loop(step, LoopConfig(mode=Pace.ACCELERATED, speed_factor=2.0), clock=clock)
    snap = loop.run(max_steps=11)
    # step 9 ends 2 ms of wall after its start; step 10 was due 0.5 ms after step 9
    assert snap.max_late_us == pytest.approx(1500.0)
    assert snap.drift_ms == pytest.approx(3.0)  # 1.5 ms of wall x 2 = 3 ms of model time


def test_real_clock_runs_every_step() -> None:
    ks: list[int] = []
    loop = Loop(lambda k, t, p: ks.append(k), LoopConfig(mode=Pace.REALTIME))
    snap = loop.run(max_steps=50)
    assert ks == list(range(50)) and snap.cycles == 50
    assert sum(snap.lateness_hist) == 50


def test_lateness_policy_skips_missed_cycles_instead_of_a_burst() -> None:
    """A 3.5 ms step: cycle 101 runs at once (2.5 ms late), the 2 grid slots it overran are
    skipped, and cycle 102 waits for the next slot (0.5 ms later) instead of running back to
    back; model time still steps by dt."""
    clock = FakeClock()
    step = Recording(clock, cost_ns=10_000)
    step.cost_at[100] = 3_500_000
    trips: list[str] = []
    loop = Loop(step, LoopConfig(dt_s=0.001, lateness=LatenessPolicy(max_late_ns=0)),
                clock=clock, on_trip=trips.append)
    snap = loop.run(max_steps=200)
    assert [c[0] for c in step.calls] == list(range(200))
    assert all(t == k * 0.001 for k, t, _ in step.calls)
    assert snap.skipped_cycles == 2 and snap.late_gt_1ms == 1
    assert step.calls[102][2] == pytest.approx(0.0005)
    assert all(p == pytest.approx(0.001) for _, _, p in step.calls[103:])
    assert trips == []


def test_lateness_policy_trips_on_one_very_late_cycle_once() -> None:
    clock = FakeClock()
    clock.wake_late_ns = {50: 12_000_000, 80: 30_000_000}
    trips: list[str] = []
    loop = Loop(Recording(), LoopConfig(lateness=LatenessPolicy()), clock=clock,
                on_trip=trips.append)
    snap = loop.run(max_steps=100)
    assert trips == ["cycle 51 started 12.0 ms late (limit 10 ms)"]
    assert snap.skipped_cycles == 12 + 30


def test_lateness_policy_trips_on_the_share_of_late_cycles_in_a_window() -> None:
    """1.5 ms late every 100th cycle (1 %) is within the limit; every 90th is not."""
    for every, tripped in ((100, False), (90, True)):
        clock = FakeClock()
        clock.wake_late_ns = {n: 1_500_000 for n in range(0, 3000, every)}
        trips: list[str] = []
        Loop(Recording(), LoopConfig(lateness=LatenessPolicy()), clock=clock,
             on_trip=trips.append).run(max_steps=3000)
        assert bool(trips) is tripped, (every, trips)
    assert trips[0].startswith("11 cycles started more than 1 ms late within")


def test_without_a_policy_late_cycles_are_caught_up_and_nothing_trips() -> None:
    clock = FakeClock()
    clock.wake_late_ns = {5: 50_000_000}
    snap = Loop(Recording(), LoopConfig(), clock=clock).run(max_steps=100)
    assert snap.skipped_cycles == 0 and snap.late_gt_1ms > 40  # the burst that followed
