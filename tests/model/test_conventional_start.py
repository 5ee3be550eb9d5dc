"""The conventional twin with the engine on the test bench starts it as a car does: the crank
at rest, the starter turns it until the engine reports that it fires (hand calculations)."""

from __future__ import annotations

import math

import pytest

from realtime_worker.model.conventional import (
    INPUT_SHAFT_INERTIA_KG_M2,
    STARTER_NO_LOAD_SPEED_RAD_S,
    STARTER_STALL_TORQUE_NM,
)
from realtime_worker.model.cycles import Cycle
from realtime_worker.model.ice import IceState, MeasuredIce
from realtime_worker.model.params import VehicleParams
from realtime_worker.model.simulation import Simulation

DT_S = 0.001
DRAG_NM = 10.0  # the bench engine's motored drag in this test (constant above rest)


def _standstill(dur_s: float) -> Cycle:
    return Cycle("standstill", [0.0, dur_s], [0.0, 0.0])


def test_starter_cranks_the_bench_engine_from_rest_to_its_balance_speed(
        conv: VehicleParams) -> None:
    sim = Simulation(conv, _standstill(10.0), DT_S, MeasuredIce(conv.ice))
    pt = sim.powertrain
    assert pt.drive.w_ice == 0.0 and pt.ice.state is IceState.OFF
    for _ in range(3000):  # 3 s, the engine never fires
        sim.set_measured_ice(-DRAG_NM if pt.drive.w_ice > 0.0 else 0.0, 0.0, False)
        sim.step()
        assert pt.ice.state is IceState.CRANKING
    # T0 (1 - w / w0) = drag  =>  w = w0 (1 - drag / T0)
    w_eq = STARTER_NO_LOAD_SPEED_RAD_S * (1.0 - DRAG_NM / STARTER_STALL_TORQUE_NM)
    assert pt.drive.w_ice == pytest.approx(w_eq, rel=1e-3)
    assert pt.drive.w_ice >= conv.ice.firing_speed_rad_s  # fast enough to fire
    # the starter's work went into the crank's kinetic energy and the drag
    e = sim.energy
    j = conv.ice.inertia_kg_m2 + INPUT_SHAFT_INERTIA_KG_M2
    assert e.starter > 0.5 * j * w_eq * w_eq
    assert abs(e.residual()) <= 1e-9 * e.starter
    assert e.fuel == 0.0
    # the engine fires: RUNNING, the starter disengages, one start counted
    sim.set_measured_ice(8.0, 2e-4, True)
    sim.step()
    assert pt.ice.state is IceState.RUNNING and pt.ice.starts == 1
    starter_j = e.starter
    for _ in range(500):
        sim.set_measured_ice(8.0, 2e-4, True)
        sim.step()
        assert pt.t_starter_nm == 0.0
    assert e.starter == starter_j
    # it stalls on the bench: cranking again
    sim.set_measured_ice(-DRAG_NM, 0.0, False)
    sim.step()
    assert pt.ice.state is IceState.CRANKING and pt.t_starter_nm >= 0.0


def test_simulated_conventional_still_starts_idling(conv: VehicleParams) -> None:
    sim = Simulation(conv, _standstill(1.0), DT_S)
    pt = sim.powertrain
    assert pt.ice.state is IceState.RUNNING
    assert pt.drive.w_ice == pytest.approx(conv.ice.idle_speed_rad_s)
    sim.step()
    assert pt.t_starter_nm == 0.0 and math.isfinite(pt.drive.w_ice)
