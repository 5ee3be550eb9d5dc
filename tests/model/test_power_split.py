"""Power split (model/planetary.py, model/power_split.py): the planetary gear set against hand
calculations (Willis, torque and power balance, kinetic energy), and whole cycles of the
Prius-like car: trace, energy balance, charge balance, the published NEDC figure, speed
shifting and the ICE on its optimal line (paper Fig. 5)."""

from __future__ import annotations

import numpy as np
import pytest

from realtime_worker.contract.units import RAD_S_PER_RPM
from realtime_worker.io.vehicle_files import VEHICLES_DIR, load_vehicle
from realtime_worker.model.channels import CHANNEL_INDEX
from realtime_worker.model.params import PlanetaryParams, VehicleParams
from realtime_worker.model.planetary import (
    SplitDynamics,
    carrier_speed,
    sun_speed,
    torque_shares,
    willis_coefficients,
)

PRIUS = VEHICLES_DIR / "prius3_power_split.yaml"
PUBLISHED_NEDC_L_100KM = 3.9  # Toyota Prius (ZVW30) EU type approval, 89 g CO2/km
THS = PlanetaryParams(z_sun=30, z_ring=78, mg2_ratio=2.636, final_drive=3.267,
                      carrier_inertia_kg_m2=0.01, ring_inertia_kg_m2=0.02)


@pytest.fixture(scope="module")
def prius() -> VehicleParams:
    return load_vehicle(PRIUS)


def test_willis_equation_by_hand() -> None:
    """rho = 30 / 78: w_sun = (1 + rho) / rho w_c - w_r / rho = 3.6 w_c - 2.6 w_r. ICE at
    2000 rpm, ring at 1000 rpm: the sun turns at 7200 - 2600 = 4600 rpm; with the carrier at
    rest (electric driving) the sun runs backwards at 2.6 x the ring."""
    a, b = willis_coefficients(THS)
    assert (a, b) == (pytest.approx(3.6), pytest.approx(2.6))
    assert sun_speed(THS, 2000.0, 1000.0) == pytest.approx(4600.0)
    assert sun_speed(THS, 0.0, 1000.0) == pytest.approx(-2600.0)
    assert carrier_speed(THS, 4600.0, 1000.0) == pytest.approx(2000.0)


def test_torque_and_power_balance_of_the_ideal_gear_set() -> None:
    """The carrier torque splits 30 : 78 to sun and ring (10 / 36 and 26 / 36), and with
    those torques the power balance T_c w_c = T_s w_s + T_r w_r holds at any speeds."""
    sun, ring = torque_shares(THS)
    assert sun == pytest.approx(30 / 108) and ring == pytest.approx(78 / 108)
    t_c = 120.0
    for w_c, w_r in ((200.0, 50.0), (150.0, 300.0), (0.0, 250.0), (300.0, -20.0)):
        w_s = sun_speed(THS, w_c, w_r)
        assert t_c * w_c == pytest.approx(sun * t_c * w_s + ring * t_c * w_r, abs=1e-9)


def test_dynamics_steady_state_and_kinetic_energy() -> None:
    """MG1 holding the ICE's reaction (T_mg1 = -T_ice / 3.6) leaves the carrier without
    acceleration and passes the ring's 26/36 of the ICE torque to the wheels
    (x final drive / r); MG2 adds T_mg2 x 2.636 x 3.267 / r. The mass matrix's kinetic energy
    equals the sum over the bodies."""
    r = 0.307
    j_ice, j_mg1, j_mg2 = 0.12, 0.02, 0.03
    d = SplitDynamics(THS, r, j_ice, j_mg1, j_mg2)
    t_ice, t_mg2 = 100.0, 50.0
    q1, q2 = d.forces(t_ice, -t_ice / 3.6, t_mg2)
    assert q1 == pytest.approx(0.0, abs=1e-12)
    assert q2 == pytest.approx(t_ice * 78 / 108 * 3.267 / r + t_mg2 * 2.636 * 3.267 / r)
    w_c, v, m = 210.0, 12.0, 1500.0
    w_r = 3.267 / r * v
    w_s = sun_speed(THS, w_c, w_r)
    ke = 0.5 * ((j_ice + 0.01) * w_c**2 + j_mg1 * w_s**2 + j_mg2 * (2.636 * w_r) ** 2
                + 0.02 * w_r**2 + m * v**2)
    assert d.kinetic_j(w_c, v, m) == pytest.approx(ke)
    assert d.w_sun(w_c, v) == pytest.approx(w_s)


def _col(rows: list[tuple[float, ...]], name: str) -> np.ndarray:
    j = CHANNEL_INDEX[name]
    return np.array([r[j] for r in rows])


@pytest.mark.parametrize("cycle", ["nedc", "wltc_class3b"])
def test_power_split_drives_the_cycle_charge_balanced(runs, prius: VehicleParams,
                                                      cycle: str) -> None:
    """Trace 100 % within +-2 km/h / +-1 s, energy residual <= 1e-6 of the fuel energy,
    |battery energy change| <= 1 % of it without SOC correction, and less fuel than the
    conventional twin of the same body and ICE (prius3_conventional.yaml)."""
    twin = runs(load_vehicle(VEHICLES_DIR / "prius3_conventional.yaml"), cycle).summary
    assert twin["trace_violation_share"] == 0.0
    s = runs(prius, cycle).summary
    assert s["fuel_l_per_100km"] < twin["fuel_l_per_100km"], (s["fuel_l_per_100km"],
                                                              twin["fuel_l_per_100km"])
    assert s["completion_pct"] == 100.0
    assert s["trace_violation_share"] == 0.0
    e = s["energy_j"]
    assert abs(e["residual"]) <= 1e-6 * e["fuel"]
    assert abs(e["battery_out"]) <= 0.01 * e["fuel"], (s["soc_end"], e["battery_out"] / e["fuel"])


def test_power_split_nedc_within_ten_percent_of_the_published_figure(
        runs, prius: VehicleParams) -> None:
    s = runs(prius, "nedc").summary
    assert s["fuel_l_per_100km"] == pytest.approx(PUBLISHED_NEDC_L_100KM, rel=0.10)


def test_speed_shifting_and_the_optimal_line(runs, prius: VehicleParams,
                                             hev: VehicleParams) -> None:
    """The power split's ICE speed is not a function of the vehicle speed: at 50 +- 2 km/h
    with the ICE running it spreads over more than 1000 rpm; its operating points lie on its
    optimal line far more closely than the P2's on its own (time-weighted BSFC excess over the
    line at the same power)."""
    out = runs(prius, "nedc")
    r = out.rows
    v = _col(r, "speed_mps") * 3.6
    on = _col(r, "ice_on") > 0.5
    w = _col(r, "ice_speed_rad_s")[on & (abs(v - 50.0) < 2.0)]
    assert w.size > 100
    assert w.max() - w.min() > 1000.0 * RAD_S_PER_RPM
    mg1 = _col(r, "mg1_speed_rad_s")
    assert np.isfinite(mg1).all() and np.abs(mg1).max() <= prius.mg1.max_speed_rad_s + 1.0
    ps = out.summary["ice_bsfc_excess_over_line_share"]
    p2 = runs(hev, "nedc").summary["ice_bsfc_excess_over_line_share"]
    assert ps < 0.01 and ps < p2 / 3, (ps, p2)
