"""Physics of the virtual bench against closed-form solutions and hand calculations."""

from __future__ import annotations

import math

import pytest

from realtime_worker.bench.interface import ParamReason
from realtime_worker.bench.virtual_plant import (
    AMBIENT_TEMP_K,
    LHV_GASOLINE_J_KG,
    Dyno,
    DynoParams,
    Ecu,
    Engine,
    EngineCurves,
    EngineParams,
)
from realtime_worker.contract.ecu_params import EcuParam
from realtime_worker.contract.units import RAD_S_PER_RPM

DT_S = 0.001
W0 = 2000.0 * RAD_S_PER_RPM


def test_pi_setpoint_step_matches_critically_damped_response() -> None:
    # Closed loop (2 wn s + wn^2) / (s + wn)^2, step: y = 1 - e^(-wn t) + wn t e^(-wn t).
    dyno = Dyno(speed_rad_s=W0)
    wn = dyno.p.natural_freq_rad_s
    step = 100.0 * RAD_S_PER_RPM  # Kp * step = 209 Nm < 450 Nm: no saturation
    worst = 0.0
    for k in range(1, 301):
        dyno.step(DT_S, W0 + step, 0.0)
        t = k * DT_S
        y = 1.0 - math.exp(-wn * t) + wn * t * math.exp(-wn * t)
        worst = max(worst, abs((dyno.speed_rad_s - W0) / step - y))
    assert worst < 0.03  # explicit Euler at wn*dt = 0.04
    assert abs(dyno.speed_rad_s - (W0 + step)) < 0.01 * step


def test_pi_rejects_a_torque_step_as_t_exp() -> None:
    # Disturbance D: dw(t) = (D / J) t e^(-wn t), peak D / (J wn e) at t = 1/wn.
    p = DynoParams()
    dyno = Dyno(p, speed_rad_s=W0)
    d_nm = 100.0
    peak = 0.0
    worst = 0.0
    for k in range(1, 501):
        dyno.step(DT_S, W0, d_nm)
        t = k * DT_S
        expected = d_nm / p.inertia_kg_m2 * t * math.exp(-p.natural_freq_rad_s * t)
        worst = max(worst, abs(dyno.speed_rad_s - W0 - expected))
        peak = max(peak, dyno.speed_rad_s - W0)
    hand_peak = d_nm / (p.inertia_kg_m2 * p.natural_freq_rad_s * math.e)
    assert peak == pytest.approx(hand_peak, rel=0.03)
    assert worst < 0.03 * hand_peak
    assert dyno.torque_nm == pytest.approx(-d_nm, abs=0.5)  # integral takes it all


def test_dyno_torque_is_limited_to_450_nm() -> None:
    dyno = Dyno()
    for _ in range(50):
        dyno.step(DT_S, 9000.0 * RAD_S_PER_RPM, 0.0)
        assert abs(dyno.torque_nm) <= 450.0
    # saturated from standstill: w = 450 / J * t
    assert dyno.speed_rad_s == pytest.approx(450.0 / 0.25 * 50 * DT_S, rel=1e-9)


def _warm(engine: Engine, seconds: float, pedal: float, dt_s: float = 0.01) -> None:
    for _ in range(round(seconds / dt_s)):
        engine.step(dt_s, pedal, True, W0)


def test_fuel_flow_by_hand() -> None:
    engine = Engine(EngineParams(), Ecu(), AMBIENT_TEMP_K)
    _warm(engine, 3.0, 0.5)
    friction = 10.0 + 15.0 * (2000.0 / 6000.0) ** 2
    torque = 0.5 * (250.0 + friction) - friction
    assert engine.torque_nm == pytest.approx(torque, abs=1e-3)
    fuel_power_w = (torque + friction) * W0 / 0.38 + 1500.0
    assert engine.s.fuel_flow_kg_s == pytest.approx(fuel_power_w / LHV_GASOLINE_J_KG, rel=1e-4)
    bsfc_g_kwh = engine.s.fuel_flow_kg_s * 3.6e9 / (torque * W0)
    assert 230.0 < bsfc_g_kwh < 280.0  # part-load BSFC of a downsized TSI engine


def test_coolant_warm_up_rate_and_thermostat() -> None:
    p = EngineParams()
    engine = Engine(p, Ecu(), AMBIENT_TEMP_K)
    _warm(engine, 1.0, 0.5)
    t1 = engine.s.coolant_temp_k
    _warm(engine, 10.0, 0.5)
    rate_k_s = (engine.s.coolant_temp_k - t1) / 10.0
    fuel_w = engine.s.fuel_flow_kg_s * LHV_GASOLINE_J_KG
    hand = p.coolant_heat_share * fuel_w / p.coolant_capacity_j_k  # losses ~1 % when cold
    assert rate_k_s == pytest.approx(hand, rel=0.03)
    _warm(engine, 1500.0, 0.5, dt_s=0.1)
    # thermostat: 87 degC opening, 8 K to fully open; 22 kW into the coolant needs ~4 %
    assert p.thermostat_open_k < engine.s.coolant_temp_k < p.thermostat_open_k + 8.0
    assert engine.s.oil_temp_k > engine.s.coolant_temp_k


def test_ecu_bounds_and_state() -> None:
    ecu = Ecu()
    assert ecu.write(EcuParam.LAMBDA_TARGET, 1.2, True) == (True, ParamReason.NONE, 1.2)
    assert ecu.write(EcuParam.LAMBDA_TARGET, 1.2001, True) == (
        False, ParamReason.ABOVE_MAX, 1.2)
    assert ecu.write(EcuParam.REV_LIMIT_RPM, 6000.0, True)[1] is ParamReason.NOT_WRITABLE_IN_STATE
    assert ecu.write(EcuParam.REV_LIMIT_RPM, 6000.0, False) == (True, ParamReason.NONE, 6000.0)
    assert ecu.write(99, 0.0, False)[1] is ParamReason.UNKNOWN_PARAM
    assert ecu.write(EcuParam.IGNITION_OFFSET_DEG, math.nan, False)[1] is (
        ParamReason.INVALID_VALUE)


def test_rev_limiter_cuts_fuel() -> None:
    ecu = Ecu()
    engine = Engine(EngineParams(), ecu, AMBIENT_TEMP_K)
    w = 6600.0 * RAD_S_PER_RPM
    for _ in range(1000):
        engine.step(DT_S, 1.0, True, w)
    assert engine.torque_nm == pytest.approx(-(10.0 + 15.0 * (6600 / 6000) ** 2), abs=0.01)
    assert engine.s.fuel_flow_kg_s == 0.0 and engine.s.running


def test_curves_can_come_from_maps() -> None:
    # any callables (e.g. the model's map tables) replace the analytic curves
    curves = EngineCurves(full_load_nm=lambda w: 200.0, friction_nm=lambda w: 20.0,
                          fuel_rate_kg_s=lambda w, t: 1e-5 * t + 2e-4)
    engine = Engine(EngineParams(), Ecu(), AMBIENT_TEMP_K, curves)
    _warm(engine, 5.0, 0.5)
    torque = 0.5 * (200.0 + 20.0) - 20.0  # 90 Nm, below the 60 % NA share: no turbo lag
    assert engine.torque_nm == pytest.approx(torque, abs=1e-3)
    assert engine.s.fuel_flow_kg_s == pytest.approx(1e-5 * torque + 2e-4, rel=1e-4)
