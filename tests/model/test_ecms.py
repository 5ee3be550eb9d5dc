"""The ECMS energy management of the P2 (StrategyParams.energy_management "ecms"): its
equivalent fuel against a hand calculation from the maps, its limits, and a whole NEDC
charge-balanced below the conventional twin."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from realtime_worker.io.cycle_files import resolve_cycle
from realtime_worker.model import em as em_model
from realtime_worker.model.battery import Battery
from realtime_worker.model.ecms import ecms_costs
from realtime_worker.model.hev_ecu import HevEcu, IceOnReason
from realtime_worker.model.ice import MapIce
from realtime_worker.model.params import VehicleParams
from realtime_worker.offline.simulate import run_cycle

ECMS = {"energy_management": "ecms"}


def _ecu(hev: VehicleParams, **strategy: float) -> HevEcu:
    assert hev.strategy is not None and hev.em is not None
    s = replace(hev.strategy, energy_management="ecms", **strategy)
    return HevEcu(s, hev.em, 300.0, hev.ice.inertia_kg_m2, hev.em.inertia_kg_m2, 1600.0, 0.1)


def test_equivalent_fuel_of_electric_driving_and_of_each_split_by_hand(
        hev: VehicleParams) -> None:
    assert hev.battery is not None and hev.em is not None
    ecu = _ecu(hev, ecms_equivalence_factor=2.8, ecms_soc_gain=0.0)
    ice, bat = MapIce(hev.ice), Battery(hev.battery, 0.5)
    w, t_dem = 200.0, 60.0  # input shaft 1910 rpm, 60 N m: 12 kW
    off, on, t_ice = ecms_costs(ecu.s, ecu.em, t_dem, ice, w, 0.5, bat, 300.0, 300.0, 240.0)
    # electric: s P_el / (eta_discharge LHV), P_el = T w / eta_motor(w, T)
    eta = hev.em.eff_motor(w, t_dem)
    lhv = hev.ice.fuel_lhv_j_kg
    assert off == pytest.approx(2.8 * t_dem * w / eta / hev.battery.eta_discharge / lhv)
    # the chosen split: its ICE fuel from the map plus the battery term of the EM's rest
    t_em = t_dem - t_ice
    p_el = em_model.electrical_power_w(hev.em, t_em, w)
    p_bat = (p_el / hev.battery.eta_discharge if p_el > 0.0
             else p_el * hev.battery.eta_charge)
    assert on == pytest.approx(hev.ice.fuel_rate(w, t_ice) + 2.8 * p_bat / lhv)
    # and no candidate torque (0 .. 240 N m in 16 steps) is cheaper
    for i in range(17):
        ti = 240.0 * i / 16
        pe = em_model.electrical_power_w(hev.em, t_dem - ti, w)
        pb = pe / hev.battery.eta_discharge if pe > 0.0 else pe * hev.battery.eta_charge
        assert hev.ice.fuel_rate(w, ti) + 2.8 * pb / lhv >= on - 1e-12


def test_battery_free_or_dear_decides_as_expected(hev: VehicleParams) -> None:
    ice = MapIce(hev.ice)
    assert hev.battery is not None
    bat = Battery(hev.battery, 0.5)
    # a free battery (s at its floor through the SOC term): electric is cheapest
    free = _ecu(hev, ecms_equivalence_factor=0.5, ecms_soc_gain=0.0)
    off, on, _ = ecms_costs(free.s, free.em, 60.0, ice, 200.0, 0.5, bat, 300.0, 300.0, 240.0)
    assert off < on
    # beyond the EM's torque, electric is impossible; below idle the ICE is
    off, on, _ = ecms_costs(free.s, free.em, 400.0, ice, 200.0, 0.5, bat, 300.0, 300.0, 240.0)
    assert math.isinf(off) and math.isfinite(on)
    off, on, _ = ecms_costs(free.s, free.em, 60.0, ice, 0.5 * hev.ice.idle_speed_rad_s, 0.5, bat,
                                 300.0, 300.0, 240.0)
    assert math.isinf(on)
    # a dear battery (SOC far below target): the ICE runs and charges
    dear = _ecu(hev, ecms_equivalence_factor=3.0, ecms_soc_gain=200.0)
    off, on, t_ice = ecms_costs(dear.s, dear.em, 60.0, ice, 200.0, 0.40, bat, 300.0, 300.0, 240.0)
    assert on < off and t_ice > 60.0


def test_ecms_on_the_whole_nedc_is_charge_balanced_and_below_the_twin(
        hev: VehicleParams, conv: VehicleParams) -> None:
    out = run_cycle(hev, resolve_cycle("nedc"), 0.001, 10.0, params=ECMS)
    s = out.summary
    e = s["energy_j"]
    assert s["trace_violation_share"] == 0.0 and s["completion_pct"] == 100.0
    assert abs(s["energy_balance_residual_share"]) <= 1e-6
    assert abs(e["battery_out"]) <= 0.01 * e["fuel"], e["battery_out"] / e["fuel"]
    twin = run_cycle(conv, resolve_cycle("nedc"), 0.001, 1.0).summary
    assert s["fuel_l_per_100km"] < 0.85 * twin["fuel_l_per_100km"]
    # the ECMS decided: its reason appears, and the ICE also stopped for electric driving
    from realtime_worker.model.channels import CHANNEL_INDEX

    reasons = [int(r[CHANNEL_INDEX["ice_on_reasons"]]) for r in out.rows]
    assert any(r & IceOnReason.ECMS for r in reasons)
    assert any(r == 0 for r in reasons[2000:])


def test_energy_management_is_checked_and_p2_only(hev: VehicleParams) -> None:
    with pytest.raises(ValueError, match="energy_management"):
        run_cycle(hev, resolve_cycle("nedc", (0.0, 20.0)), 0.001,
                  params={"energy_management": "dp"})
    from realtime_worker.io.vehicle_files import load_vehicle, vehicle_path

    split = load_vehicle(vehicle_path("prius3_power_split"))
    with pytest.raises(ValueError, match="energy_management"):
        run_cycle(split, resolve_cycle("nedc", (0.0, 20.0)), 0.001, params=ECMS)
