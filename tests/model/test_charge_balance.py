"""Charge balance of the default P2 (issue 15): the HEV-ECU's SOC control against hand
calculations, and on whole cycles, without any SOC correction, the battery ends where it
started to within 1 % of the fuel energy burnt.

The battery energy is SOC x E_nom (the paper's SOC = E_bat / E_bat,nom); the fuel energy is the
fuel mass times the LHV of the vehicle's ICE parameters. The cycle runs are the session's
shared ones (tests/model/conftest.py).
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from realtime_worker.model.battery import Battery
from realtime_worker.model.hev_ecu import HevEcu, HevMode
from realtime_worker.model.ice import MapIce
from realtime_worker.model.params import VehicleParams

CHARGE_BALANCE_SHARE = 0.01  # |E_bat,end - E_bat,start| <= 1 % of the fuel energy
RESIDUAL_SHARE = 1e-6  # energy account residual, share of the fuel energy


V_MPS = 20.0  # 72 km/h: above the e-drive speed limit, the ICE runs coupled (split)
W_RAD_S = 200.0  # ICE = EM speed, K0 locked
T_DEMAND_NM = 50.0  # driver's demand at the gearbox input
K_ACTIVE = 10.0  # wheel force per input torque (1/m), any value: demand = T_DEMAND_NM


def _split_step(hev: VehicleParams, soc_eff: float) -> tuple[HevEcu, MapIce]:
    """One ECU step at V_MPS with the ICE running and coupled, from the battery SOC that gives
    the effective SOC ``soc_eff`` by the hand formula soc + share x 1/2 lambda m v^2 / E_nom."""
    assert hev.strategy is not None and hev.battery is not None and hev.em is not None
    s = replace(hev.strategy, soc_target=0.51, soc_target_kinetic_share=0.6,
                soc_control_gain_w=10e3, soc_control_deadband=0.002,
                load_increase_power_max_w=15e3, load_reduction_power_max_w=10e3)
    m = hev.body.rot_mass_coeff * hev.body.mass_kg
    e_nom = hev.battery.energy_nom_j
    soc = soc_eff - 0.6 * 0.5 * m * V_MPS**2 / e_nom
    assert hev.gearbox is not None
    ecu = HevEcu(s, hev.em, 400.0, hev.ice.inertia_kg_m2, hev.em.inertia_kg_m2, m,
                 hev.gearbox.sync_tau_s)
    ice = MapIce(hev.ice, running=True)
    ecu.step(0.001, V_MPS, T_DEMAND_NM * K_ACTIVE, 0.0, K_ACTIVE, ice, W_RAD_S, W_RAD_S, True,
             Battery(hev.battery, soc), -1.0, 300.0, 300.0)
    assert ecu.soc_eff == pytest.approx(soc_eff, abs=1e-12)
    return ecu, ice


def test_soc_control_charges_in_proportion_below_the_target(hev: VehicleParams) -> None:
    # 0.3 % below the dead band: 10 kW per % x 0.3 % = 3 kW, at 200 rad/s 15 N m of load
    # increase (the efficient line and the 20 N m minimum would ask more: the SOC control
    # limits)
    ecu, _ = _split_step(hev, 0.51 - 0.002 - 0.003)
    o = ecu.out
    assert o.mode is HevMode.LOAD_INCREASE
    assert o.t_em_nm == pytest.approx(-3000.0 / W_RAD_S, rel=1e-9)
    assert o.t_ice_target_nm == pytest.approx(T_DEMAND_NM + 3000.0 / W_RAD_S, rel=1e-9)


def test_soc_control_is_capped_by_the_load_increase_power(hev: VehicleParams) -> None:
    # 5.8 % below: 58 kW asked, capped at 15 kW = 75 N m at 200 rad/s, or the efficient line
    # 0.7 x full load, whichever is less
    ecu, ice = _split_step(hev, 0.45)
    t_line = 0.7 * ice.max_torque_nm(W_RAD_S) - T_DEMAND_NM
    assert ecu.out.mode is HevMode.LOAD_INCREASE
    assert -ecu.out.t_em_nm == pytest.approx(min(15e3 / W_RAD_S, t_line), rel=1e-9)


def test_soc_control_is_idle_in_its_dead_band(hev: VehicleParams) -> None:
    for soc_eff in (0.51 - 0.0019, 0.51, 0.51 + 0.0019):
        ecu, _ = _split_step(hev, soc_eff)
        assert ecu.out.mode is HevMode.ICE_ONLY, soc_eff
        assert ecu.out.t_em_nm == 0.0
        assert ecu.out.t_ice_target_nm == pytest.approx(T_DEMAND_NM, rel=1e-12)


def test_soc_control_reduces_the_ice_load_above_the_target(hev: VehicleParams) -> None:
    # 0.4 % above the dead band: 4 kW from the battery, 20 N m of the 50 N m demand by the EM
    ecu, _ = _split_step(hev, 0.51 + 0.002 + 0.004)
    o = ecu.out
    assert o.mode is HevMode.BOOST
    assert o.t_em_nm == pytest.approx(4000.0 / W_RAD_S, rel=1e-9)
    assert o.t_ice_target_nm + o.t_em_nm == pytest.approx(T_DEMAND_NM, rel=1e-12)
    # far above: capped at 10 kW = 50 N m, all the demand; the ICE is never motored
    ecu, _ = _split_step(hev, 0.60)
    assert ecu.out.t_em_nm == pytest.approx(T_DEMAND_NM, rel=1e-9)
    assert ecu.out.t_ice_target_nm == pytest.approx(0.0, abs=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("cycle", ["nedc", "wltc_class3b"])
def test_p2_is_charge_balanced_without_correction(runs, hev: VehicleParams,
                                                  conv: VehicleParams, cycle: str) -> None:
    assert hev.battery is not None
    s = runs(hev, cycle).summary
    assert s["soc_start"] == pytest.approx(hev.soc_init, abs=1e-12)  # its default SOC
    e_fuel = s["fuel_kg"] * hev.ice.fuel_lhv_j_kg
    d_bat = (s["soc_end"] - s["soc_start"]) * hev.battery.energy_nom_j
    assert abs(d_bat) <= CHARGE_BALANCE_SHARE * e_fuel, (s["soc_start"], s["soc_end"],
                                                          d_bat / e_fuel)
    # ... while following the trace and keeping the energy account
    assert s["trace_violation_share"] == 0.0  # 100 % within +-2 km/h / +-1 s
    assert s["speed_error_max_kmh"] < 2.0
    assert abs(s["energy_j"]["residual"]) <= RESIDUAL_SHARE * e_fuel
    # ... and burning less than the conventional twin, uncorrected
    c = runs(conv, cycle).summary
    assert s["fuel_kg"] < c["fuel_kg"], (s["fuel_kg"], c["fuel_kg"])
