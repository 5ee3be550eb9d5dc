"""Each component's step against hand-computed values."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from realtime_worker.model import em as em_model
from realtime_worker.model.battery import Battery
from realtime_worker.model.clutch import ClutchState, clutch_state
from realtime_worker.model.driver import Driver
from realtime_worker.model.drivetrain import Coupling, DrivetrainState
from realtime_worker.model.drivetrain import step as dt_step
from realtime_worker.model.ice import IceState, MapIce
from realtime_worker.model.params import VehicleParams


# -- battery: Eqs. 11-14 -------------------------------------------------------------------
def test_battery_discharge_and_charge_follow_eqs_11_to_14(hev: VehicleParams) -> None:
    assert hev.battery is not None
    bp = replace(hev.battery, eta_charge=0.95, eta_discharge=0.96)
    bat = Battery(bp, 0.5)
    e0 = bat.energy_j
    bat.step(1.0, 10_000.0)  # 10 kW at the terminals for 1 s
    assert bat.energy_j == pytest.approx(e0 - 10_000.0 / 0.96)  # Eq. 12
    assert bat.loss_w == pytest.approx(10_000.0 / 0.96 - 10_000.0)
    e1 = bat.energy_j
    bat.step(2.0, -5_000.0)  # 5 kW charging for 2 s
    assert bat.energy_j == pytest.approx(e1 + 2.0 * 0.95 * 5_000.0)  # Eq. 11, 13
    assert bat.soc == pytest.approx(bat.energy_j / bp.energy_nom_j)  # Eq. 14


def test_battery_limits_vanish_at_the_soc_window(hev: VehicleParams) -> None:
    assert hev.battery is not None
    low = Battery(hev.battery, hev.battery.soc_min)
    high = Battery(hev.battery, hev.battery.soc_max)
    assert low.discharge_limit_w() == 0.0 and low.charge_limit_w() > 0.0
    assert high.charge_limit_w() == 0.0 and high.discharge_limit_w() > 0.0


# -- electric machine ----------------------------------------------------------------------
def test_em_electrical_power_motor_and_generator(hev: VehicleParams) -> None:
    p = hev.em
    assert p is not None
    w, t = 300.0, 150.0
    eta_m = p.eff_motor(w, t)
    eta_g = p.eff_generator(w, t)
    assert 0.8 < eta_m < 1.0 and 0.8 < eta_g < 1.0
    assert em_model.electrical_power_w(p, t, w) == pytest.approx(t * w / eta_m)
    assert em_model.electrical_power_w(p, -t, w) == pytest.approx(-t * w * eta_g)
    # constant power above base speed: 75 kW at 6000 rpm
    w6000 = 6000 * math.pi / 30
    assert em_model.torque_limit_nm(p, w6000) * w6000 == pytest.approx(75_000, rel=0.01)
    # the electrical-power inverse stays within the requested power
    t_lim = em_model.torque_for_electrical_power(p, 20_000.0, w)
    assert em_model.electrical_power_w(p, t_lim, w) <= 20_000.0 * 1.01


# -- ICE map model ---------------------------------------------------------------------------
def test_ice_torque_follows_first_order_lag_below_boost(hev: VehicleParams) -> None:
    ip = replace(hev.ice, tau_manifold_s=0.05)
    ice = MapIce(ip, running=True)
    w = 2000 * math.pi / 30
    t_target = 0.4 * ip.full_load(w)  # below the naturally aspirated share (0.55)
    dt = 0.001
    for _ in range(50):  # one time constant
        ice.step(dt, w, t_target, True)
    # discrete lag x += (u - x) dt/(tau + dt): x_n = u (1 - (tau/(tau+dt))^n)
    expected = t_target * (1 - (0.05 / 0.051) ** 50)
    assert ice.torque_nm == pytest.approx(expected, rel=1e-9)
    assert expected == pytest.approx(t_target * (1 - math.exp(-1)), rel=0.02)
    assert ice.fuel_rate_kg_s == pytest.approx(ip.fuel_rate(w, ice.torque_nm))


def test_ice_full_load_overrun_cutoff_and_max_speed(hev: VehicleParams) -> None:
    ip = hev.ice
    ice = MapIce(ip, running=True)
    w = 3000 * math.pi / 30
    for _ in range(5000):
        ice.step(0.001, w, 1000.0, True)
    assert ice.torque_nm == pytest.approx(ip.full_load(w), rel=1e-3)
    ice.step(0.001, w, -50.0, True)  # overrun: fuel cut, friction torque
    assert ice.fuel_rate_kg_s == 0.0
    assert ice.torque_nm == pytest.approx(-ip.friction(w))
    ice.step(0.001, ip.max_speed_rad_s + 1.0, 100.0, True)  # rev limiter
    assert ice.fuel_rate_kg_s == 0.0


def test_ice_idle_controller_holds_idle_speed(hev: VehicleParams) -> None:
    """Free crankshaft: J dw/dt = T_ice; the idle PI settles at the idle speed."""
    ip = hev.ice
    ice = MapIce(ip, running=True)
    w = ip.idle_speed_rad_s - 10.0
    dt = 0.001
    for _ in range(10_000):
        ice.step(dt, w, 0.0, True)
        w += ice.torque_nm / ip.inertia_kg_m2 * dt - 2.0 / ip.inertia_kg_m2 * dt  # 2 Nm load
    assert w == pytest.approx(ip.idle_speed_rad_s, abs=2.0)
    assert ice.fuel_rate_kg_s > 0.0


def test_ice_start_states(hev: VehicleParams) -> None:
    ice = MapIce(hev.ice, running=False)
    ice.step(0.001, 10.0, 50.0, True)
    assert ice.state is IceState.CRANKING and ice.fuel_rate_kg_s == 0.0
    ice.step(0.001, hev.ice.firing_speed_rad_s + 1.0, 50.0, True)
    assert ice.state is IceState.RUNNING and ice.starts == 1
    ice.step(0.001, 200.0, 50.0, False)
    assert ice.state is IceState.OFF and ice.torque_nm == pytest.approx(-hev.ice.friction(200.0))


# -- clutches ------------------------------------------------------------------------------
def test_slipping_clutch_transmits_capacity_and_locks_with_momentum_conserved() -> None:
    """ICE spun up by a slipping K0: J_ice dw/dt = C (hand calculation), then lock-up."""
    k0 = Coupling(1.0, 40.0, False)
    s = DrivetrainState(k0, (Coupling(10.0, 0.0, False),))
    s.w_em = 100.0
    j_ice, j_em = 0.15, 0.08
    dt_step(s, 0.001, j_ice, j_em, 1000.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, True)
    assert k0.torque_nm == pytest.approx(-40.0)  # ICE slower: torque flows EM -> ICE
    assert s.w_ice == pytest.approx(40.0 / j_ice * 0.001)
    assert s.w_em == pytest.approx(100.0 - 40.0 / j_em * 0.001)
    momentum = j_ice * s.w_ice + j_em * s.w_em
    for _ in range(1000):
        dt_step(s, 0.001, j_ice, j_em, 1000.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, True)
        if k0.locked:
            break
    assert k0.locked and clutch_state(k0) is ClutchState.LOCKED
    assert s.w_ice == s.w_em
    assert j_ice * s.w_ice + j_em * s.w_em == pytest.approx(momentum, rel=1e-9)
    # analytic common speed of two free inertias: (J_em w_em0) / (J_ice + J_em)
    assert s.w_ice == pytest.approx(j_em * 100.0 / (j_ice + j_em), rel=1e-6)


def test_locked_clutch_releases_when_capacity_is_exceeded() -> None:
    k0 = Coupling(1.0, 30.0, True)
    s = DrivetrainState(k0, (Coupling(10.0, 0.0, False),))
    s.w_ice = s.w_em = 100.0
    # 200 Nm on the ICE, nothing on the EM: a rigid joint would need 200*0.08/0.23 = 70 Nm
    dt_step(s, 0.001, 0.15, 0.08, 1000.0, 200.0, 0.0, 0.0, 0.0, 0.0, 0.0, True)
    assert not k0.locked
    assert k0.torque_nm == pytest.approx(30.0)
    assert s.w_em == pytest.approx(100.0 + 30.0 / 0.08 * 0.001)


# -- driver ------------------------------------------------------------------------------------
def test_driver_never_presses_both_pedals_and_winds_up_no_further(hev: VehicleParams) -> None:
    d = Driver(hev.driver)
    for err in (5.0, -5.0, 0.5, -0.5, 20.0):
        for _ in range(200):
            d.step(0.001, 10.0, 10.0 + err, 10.0 + err, 0.0, 3000.0, 15000.0)
            assert d.pedal_accel == 0.0 or d.pedal_brake == 0.0
            assert 0.0 <= d.pedal_accel <= 1.0 and 0.0 <= d.pedal_brake <= 1.0
    # saturated for a long time: the integral stays bounded by its limit
    for _ in range(20_000):
        d.step(0.001, 0.0, 30.0, 30.0, 0.0, 100.0, 15000.0)
    assert d.pedal_accel == 1.0
    assert abs(d.integral_n) <= hev.driver.integral_limit_n


def test_driver_feed_forward_alone_gives_the_required_pedal(hev: VehicleParams) -> None:
    d = Driver(hev.driver)
    d.step(0.001, 10.0, 10.0, 10.0, 1200.0, 4000.0, 15000.0)  # no error: pedal = FF / F_max
    assert d.pedal_accel == pytest.approx(1200.0 / 4000.0)
    d2 = Driver(hev.driver)
    d2.step(0.001, 0.0, 0.0, 0.0, 150.0, 4000.0, 15000.0)  # standing at a stop: hold brake
    assert d2.pedal_accel == 0.0 and d2.pedal_brake == hev.driver.standstill_brake


def test_safe_stop_opens_clutches_zeroes_em_and_brakes_to_rest(hev: VehicleParams) -> None:
    from realtime_worker.io.cycle_files import load_cycle_csv
    from realtime_worker.model.p2 import ParallelP2
    from realtime_worker.model.simulation import Simulation

    cyc = load_cycle_csv("time_s,speed_kmh\n0,0\n10,60\n60,60\n", name="t")
    sim = Simulation(hev, cyc, 0.001)
    pt = sim.powertrain
    assert isinstance(pt, ParallelP2)
    while sim.t_s < 15.0:
        sim.step()
    assert sim.drive.v > 15.0
    sim.safe_stop = True
    sim.step()  # one step later: pedal 0, EM torque 0, every clutch open
    assert sim.driver.pedal_accel == 0.0 and pt.t_em_nm == 0.0
    assert all(c.capacity_nm == 0.0 and not c.locked for c in pt.clutches)
    assert pt.k0.capacity_nm == 0.0 and not pt.k0.locked
    while sim.drive.v > 0.0 and sim.t_s < 40.0:
        sim.step()
    assert sim.drive.v == 0.0  # braked to standstill
    assert abs(sim.energy.residual()) < 1e-6 * max(sim.energy.fuel, 1e6)


def test_a_free_crank_and_input_shaft_stop_at_rest_never_turn_backwards() -> None:
    """K0 a rigid joint, every driving clutch open, the unfuelled ICE's drag -10 Nm: the
    pair decelerates at 10 / (J_ice + J_in) (hand calculation) and stays at rest."""
    k0 = Coupling(1.0, math.inf, True)
    s = DrivetrainState(k0, (Coupling(10.0, 0.0, False),))
    j_ice, j_in = 0.15, 0.02
    s.w_ice = s.w_em = 5.0
    dt_step(s, 0.001, j_ice, j_in, 1000.0, -10.0, 0.0, 0.0, 0.0, 0.0, 0.0, True)
    assert s.w_ice == pytest.approx(5.0 - 10.0 / (j_ice + j_in) * 0.001)
    for _ in range(200):  # 5 rad/s is gone after 85 ms
        dt_step(s, 0.001, j_ice, j_in, 1000.0, -10.0, 0.0, 0.0, 0.0, 0.0, 0.0, True)
        assert s.w_ice >= 0.0 and s.w_em == s.w_ice
    assert s.w_ice == 0.0 and s.t_ice_applied_nm == 0.0  # held by its friction
    # fuelled, a negative torque is a real (motoring) load: not held
    dt_step(s, 0.001, j_ice, j_in, 1000.0, -10.0, 0.0, 0.0, 0.0, 0.0, 0.0, False)
    assert s.w_ice < 0.0
