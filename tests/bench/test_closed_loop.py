"""CanBench <-> VirtualBench over a real python-can virtual bus: dyno speed control and the
engine's torque response against the analytic first-order solutions."""

from __future__ import annotations

import math

import pytest

from realtime_worker.bench.interface import BenchState
from realtime_worker.bench.virtual_plant import (
    EngineParams,
    friction_torque_nm,
    full_load_torque_nm,
)
from realtime_worker.contract.units import RAD_S_PER_RPM
from tests.bench.conftest import DT_S, Rig, cmd

TAU_S = EngineParams().tau_torque_s
TAU_TURBO_S = EngineParams().tau_turbo_s
# Hand calculation at 2000 rpm: friction 10 + 15 * (2000/6000)^2, full load 250 Nm (flat
# 1500..3500 rpm), naturally aspirated share 60 % = 150 Nm.
FRICTION_2000_NM = 10.0 + 15.0 * (2000.0 / 6000.0) ** 2
FULL_LOAD_2000_NM = 250.0


def test_hand_calculated_curves() -> None:
    w = 2000.0 * RAD_S_PER_RPM
    assert friction_torque_nm(w) == pytest.approx(FRICTION_2000_NM)
    assert full_load_torque_nm(w) == pytest.approx(FULL_LOAD_2000_NM)
    # 110 kW at 5000 and 6000 rpm: T = P / w
    for n in (5000.0, 5500.0, 6000.0):
        assert full_load_torque_nm(n * RAD_S_PER_RPM) * n * RAD_S_PER_RPM == pytest.approx(110e3)


def test_dyno_reaches_2000_rpm_and_holds(rig: Rig) -> None:
    rig.bench.activate()
    assert rig.run_until(
        lambda m: m.valid and abs(m.speed_rad_s / RAD_S_PER_RPM - 2000.0) < 5.0,
        cmd(2000, 0.5), deadline_s=1.0,
    )
    rig.run(1.0, cmd(2000, 0.5))
    tail = rig.history[-500:]
    mean_rpm = sum(m.speed_rad_s for m in tail) / len(tail) / RAD_S_PER_RPM
    assert mean_rpm == pytest.approx(2000.0, abs=0.5)  # integral action: no offset
    assert all(abs(m.speed_rad_s / RAD_S_PER_RPM - 2000.0) < 4.0 for m in tail)  # noise 0.5 rpm
    assert all(m.valid for m in tail) and not rig.bench.pop_alarms()
    last = tail[-1]
    assert last.ice_running and last.bench_state is BenchState.TRACKING
    # the dyno absorbs the engine torque in steady state
    assert last.dyno_torque_nm == pytest.approx(-last.torque_nm, abs=1.5)


def _expected_after_step(t_s: float, t0_s: float, start_nm: float, end_nm: float,
                         tau_s: float) -> float:
    return end_nm + (start_nm - end_nm) * math.exp(-(t_s - t0_s) / tau_s)


def test_torque_step_is_first_order_with_the_engine_lag(active_rig: Rig) -> None:
    rig = active_rig
    before = rig.history[-200:]
    start = sum(m.torque_nm for m in before) / len(before)
    assert start == pytest.approx(-FRICTION_2000_NM, abs=0.1)  # motoring drag, pedal 0
    t0 = rig.k * DT_S  # the pedal step is written in this cycle
    end = 0.5 * (FULL_LOAD_2000_NM + FRICTION_2000_NM) - FRICTION_2000_NM  # 119.17 Nm
    rig.run(6 * TAU_S, cmd(2000, 0.5))
    response = [m for m in rig.history if m.t_s > t0]
    errors = [
        m.torque_nm - _expected_after_step(m.t_s, t0, start, end, TAU_S) for m in response
    ]
    # noise sigma 0.2 Nm, the speed dip changes friction by < 0.1 Nm
    assert max(abs(e) for e in errors) < 1.2
    at_tau = min(response, key=lambda m: abs(m.t_s - t0 - TAU_S))
    assert (at_tau.torque_nm - start) / (end - start) == pytest.approx(1 - math.exp(-1), abs=0.01)
    assert response[-1].torque_nm == pytest.approx(end, abs=1.0)


def test_full_pedal_shows_the_turbo_lag(active_rig: Rig) -> None:
    rig = active_rig
    start = -FRICTION_2000_NM
    na_nm = 0.6 * FULL_LOAD_2000_NM  # fast part up to the naturally aspirated torque
    boost_nm = FULL_LOAD_2000_NM - na_nm  # the rest comes with the turbo lag
    t0 = rig.k * DT_S
    rig.run(3.0, cmd(2000, 1.0))
    response = [m for m in rig.history if m.t_s > t0]
    worst = 0.0
    for m in response:
        dt = m.t_s - t0
        expected = na_nm + (start - na_nm) * math.exp(-dt / TAU_S) + boost_nm * (
            1.0 - math.exp(-dt / TAU_TURBO_S))
        worst = max(worst, abs(m.torque_nm - expected))
    assert worst < 1.5
    assert response[-1].torque_nm == pytest.approx(FULL_LOAD_2000_NM, abs=1.0)
    # boosted: charge (250 + f) / (150 + f) of ambient
    boost_ratio = (FULL_LOAD_2000_NM + FRICTION_2000_NM) / (na_nm + FRICTION_2000_NM)
    assert response[-1].manifold_pressure_pa == pytest.approx(101_325.0 * boost_ratio, rel=0.01)


def test_measurements_are_plausible_si(active_rig: Rig) -> None:
    m = active_rig.run(0.2, cmd(2000, 0.5))
    assert 280.0 < m.coolant_temp_k < 300.0  # cold start at 20 degC, warming slowly
    assert m.oil_temp_k > 280.0 and m.exhaust_temp_k > m.coolant_temp_k
    # fuel: brake power / (brake efficiency) / LHV -> a few kg/h at 25 kW
    brake_w = m.torque_nm * m.speed_rad_s
    bsfc_g_kwh = m.fuel_flow_kg_s * 3.6e9 / brake_w
    assert 200.0 < bsfc_g_kwh < 400.0
    assert 0.95 < m.lambda_ < 1.05 and m.nox_ppm > 0.0
    # part load below the naturally aspirated limit: throttled, below ambient
    assert 30e3 < m.manifold_pressure_pa < m.ambient_pressure_pa
    assert m.ambient_pressure_pa == pytest.approx(101_325.0, abs=10.0)
    assert m.oil_pressure_pa == pytest.approx(400e3 * 2000.0 / 3000.0, rel=0.01)


def test_deactivate_hands_over_to_the_bench_safe_stop(active_rig: Rig) -> None:
    rig = active_rig
    rig.bench.deactivate(success=True)
    assert rig.run_until(lambda m: m.speed_rad_s < 1.0, None, deadline_s=2.0)
    m = rig.history[-1]
    assert not m.ice_running and m.bench_state is BenchState.SAFE_STOP
    assert m.bench_fault_bits == 0  # a requested stop is no fault
