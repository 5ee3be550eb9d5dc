"""Charge balance of the default P2 on whole cycles (issue 15): without any SOC correction the
battery ends where it started, to within 1 % of the fuel energy burnt.

The battery energy is SOC x E_nom (the paper's SOC = E_bat / E_bat,nom); the fuel energy is the
fuel mass times the LHV of the vehicle's ICE parameters. The runs are the session's shared
ones (tests/model/conftest.py).
"""

from __future__ import annotations

import pytest

from realtime_worker.model.params import VehicleParams

pytestmark = pytest.mark.slow

CHARGE_BALANCE_SHARE = 0.01  # |E_bat,end - E_bat,start| <= 1 % of the fuel energy
RESIDUAL_SHARE = 1e-6  # energy account residual, share of the fuel energy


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
