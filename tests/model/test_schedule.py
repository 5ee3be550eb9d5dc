"""A control schedule the P2's HEV-ECU follows (model/schedule.py): its clock and start lead
by hand, the ECU's commands under it, refusals, and a DP's decisions replayed through the
forward model (offline/dp.py)."""

from __future__ import annotations

import pytest

from realtime_worker.model.battery import Battery
from realtime_worker.model.cycles import Cycle
from realtime_worker.model.gearbox import NO_SYNC
from realtime_worker.model.hev_ecu import HevEcu, HevMode, IceOnReason
from realtime_worker.model.ice import IceState, MapIce
from realtime_worker.model.params import VehicleParams
from realtime_worker.model.schedule import ControlSchedule
from realtime_worker.model.simulation import Simulation


def test_clock_and_start_lead_by_hand() -> None:
    """Steps of 1 s, the model at 0.25 s, lead 0.5 s: at t = 0, 0.25, 0.5, 0.75, 1.0 the
    step now is 0, 0, 0, 0, 1 and the step ahead 0, 0, 1, 1, 1; past the end the last step
    holds. The ICE is wanted from t = 0.5 (half a second before step 1, which has it on)."""
    s = ControlSchedule(1.0, [1, 2], [False, True], [0.0, 80.0], start_lead_s=0.5)
    seen = []
    for _ in range(5):
        s.advance(0.25)
        seen.append((s.k, s.k_ahead, s.ice_wanted(), s.ice_torque_nm()))
    assert seen == [(0, 0, False, 0.0), (0, 0, False, 0.0), (0, 1, True, 80.0),
                    (0, 1, True, 80.0), (1, 1, True, 80.0)]
    for _ in range(20):
        s.advance(0.25)
    assert (s.k, s.k_ahead) == (1, 1)


@pytest.mark.parametrize(("args", "message"), [
    ((0.0, [1], [True], [1.0]), "dt_s must be > 0"),
    ((1.0, [1, 2], [True], [1.0]), "same length"),
    ((1.0, [], [], []), "same length"),
    ((1.0, [-1], [True], [1.0]), "gear below 0"),
])
def test_bad_schedules_are_refused(args: tuple[float, list[int], list[bool], list[float]],
                                   message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ControlSchedule(*args)
    with pytest.raises(ValueError, match="start_lead_s"):
        ControlSchedule(1.0, [1], [True], [1.0], start_lead_s=1.0)


def _ecu(hev: VehicleParams) -> HevEcu:
    assert hev.strategy is not None and hev.em is not None
    return HevEcu(hev.strategy, hev.em, 300.0, hev.ice.inertia_kg_m2, hev.em.inertia_kg_m2,
                  1600.0, 0.1)


def test_the_ecu_follows_the_schedule(hev: VehicleParams) -> None:
    """Driving 60 N m at the input at 20 m/s (SPEED alone would start the rule-based ECU's
    ICE): with the ICE off in the schedule it drives electrically; with it on and running
    coupled it asks the ICE for the scheduled 100 N m and the EM for 60 - 100 = -40 N m
    (charging); the gear asked is the schedule's."""
    assert hev.battery is not None
    ice, bat = MapIce(hev.ice), Battery(hev.battery, 0.55)
    ecu = _ecu(hev)
    ecu.schedule = ControlSchedule(1.0, [3, 5], [False, True], [0.0, 100.0], start_lead_s=0.0)
    k_active, w = 10.0, 200.0
    o = ecu.step(0.5, 20.0, 600.0, 0.0, k_active, ice, 0.0, w, False, bat, NO_SYNC, 300.0, 300.0)
    assert o.mode is HevMode.ELECTRIC and o.reasons == IceOnReason.NONE
    assert o.t_em_nm == pytest.approx(60.0) and o.gear_request == 3
    ecu.step(0.5, 20.0, 600.0, 0.0, k_active, ice, 0.0, w, False, bat, NO_SYNC, 300.0, 300.0)
    ice.state = IceState.RUNNING  # the start is done: running and coupled
    o = ecu.step(0.5, 20.0, 600.0, 0.0, k_active, ice, w, w, True, bat, NO_SYNC, 300.0, 300.0)
    assert o.reasons & IceOnReason.SCHEDULE and o.mode is HevMode.LOAD_INCREASE
    assert o.t_ice_target_nm == pytest.approx(100.0) and o.t_em_nm == pytest.approx(-40.0)
    assert o.gear_request == 5
    # the EM's torque limit still starts the ICE, as without a schedule
    ecu2 = _ecu(hev)
    ecu2.schedule = ControlSchedule(1.0, [3], [False], [0.0], start_lead_s=0.0)
    o = ecu2.step(0.5, 20.0, 3500.0, 0.0, k_active, MapIce(hev.ice), 0.0, w, False, bat, NO_SYNC,
                  300.0, 300.0)
    assert o.reasons & IceOnReason.TORQUE and o.mode is HevMode.ICE_START


def test_the_gearbox_takes_the_scheduled_gear(hev: VehicleParams) -> None:
    """A 60 s cruise at 50 km/h: its own shift schedule puts the DCT in a high gear; held in
    2nd by the schedule it stays there once moving (and still in 1st below 0.5 m/s)."""
    cyc = Cycle("cruise", [0.0, 10.0, 60.0], [0.0, 50 / 3.6, 50 / 3.6])
    own = Simulation(hev, cyc, 0.001)
    held = Simulation(hev, cyc, 0.001)
    held.set_control_schedule(ControlSchedule(1.0, [2] * 60, [False] * 60, [0.0] * 60))
    gears_own, gears_held = set(), set()
    for k in range(60_000):
        own.step()
        held.step()
        if k > 20_000:
            gears_own.add(own.gearbox.gear)
            gears_held.add(held.gearbox.gear)
    assert gears_held == {2} and min(gears_own) > 2


def test_only_a_p2_takes_a_schedule(conv: VehicleParams) -> None:
    sim = Simulation(conv, Cycle("rest", [0.0, 10.0], [0.0, 0.0]), 0.001)
    with pytest.raises(ValueError, match="needs a parallel P2, not conventional"):
        sim.set_control_schedule(ControlSchedule(1.0, [1], [True], [1.0]))
