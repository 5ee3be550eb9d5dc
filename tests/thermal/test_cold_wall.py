"""Cold-wall heat loss: the hot wall-heat map scaled by (T_g - T_w) / (T_g - T_w - (T_ref - T_c)).

Checks by hand: the factor of a soaked engine; ~1 in the warmed-up state at any load (the
map's own condition); the network takes the scaled wall heat; the coupling burns
share x (factor - 1) of the hot fuel extra for it and the network's energy account closes."""

from __future__ import annotations

import pytest

from realtime_worker.contract.runspec import RunSpec
from realtime_worker.io.vehicle_files import VEHICLES_DIR, read_vehicle
from realtime_worker.model.ice_thermal import ThermalEngine, ThermalState
from realtime_worker.model.ice_thermal_link import ThermalCoupling, ThermalIceSetup
from realtime_worker.model.maps import Table2D
from realtime_worker.model.thermal_params import NO_COLD_START_MEASURES, ThermalParams
from realtime_worker.setup.build import ice_choice, thermal_setup

P = ThermalParams()
AMB_K = 296.15


def _factor(t_wall_k: float, t_coolant_k: float) -> float:
    d = P.wall_gas_temp_k - t_wall_k
    return d / (d - (P.wall_ref_coolant_k - t_coolant_k))


def test_factor_of_a_soaked_engine_by_hand(wall_map: Table2D) -> None:
    for t in (253.15, 293.15, 323.15):
        eng = ThermalEngine(P, wall_map, ThermalState.uniform(t))
        assert eng.wall_factor == pytest.approx(_factor(t, t), rel=1e-12)
    # 20 degC soak: (1000 - 293.15) / (1000 - 293.15 - 70) = 1.1099
    assert _factor(293.15, 293.15) == pytest.approx(1.1099, abs=1e-4)


def test_factor_is_one_for_a_hot_engine_at_any_load(wall_map: Table2D) -> None:
    """The hot engine reproduces the map: with the coolant at the map's 90 degC the factor
    is 1 whatever the wall temperature (i.e. the load) is; the warmed-up state (coolant
    88 degC) is within 0.5 %; hotter than the reference it drops below 1."""
    assert _factor(390.0, P.wall_ref_coolant_k) == 1.0
    assert _factor(480.0, P.wall_ref_coolant_k) == 1.0
    eng = ThermalEngine.warmed_up(P, wall_map, AMB_K)
    assert eng.wall_factor == pytest.approx(1.0, abs=5e-3)
    assert ThermalEngine(P, wall_map, ThermalState.uniform(380.0)).wall_factor < 1.0


def test_network_takes_the_scaled_wall_heat(wall_map: Table2D) -> None:
    eng = ThermalEngine(P, wall_map, ThermalState.uniform(AMB_K))
    f = eng.wall_factor
    fuel_w, brake_w, speed = 20e3, 5e3, 200.0
    eng.step(P.update_period_s, speed, fuel_w, brake_w, 1e3, 10.0, AMB_K)
    expect = wall_map(speed, brake_w / speed) * f * fuel_w * P.update_period_s
    assert eng.energy().wall_heat_j == pytest.approx(expect, rel=1e-12)
    for _ in range(100):  # warming up: the factor falls towards 1
        eng.step(1.0, speed, fuel_w, brake_w, 1e3, 10.0, AMB_K)
    assert 1.0 < eng.wall_factor < f - 0.01


def test_coupling_burns_the_extra_wall_heat() -> None:
    """Zero-load step at 200 rad/s from a 20 degC soak, ECU measures off: burned fuel =
    hot fuel x (1 + share x (factor - 1)), booked as cold_wall_fuel_kg."""
    base = thermal_setup(ice_choice(read_vehicle(VEHICLES_DIR / "golf_tsi_conventional.yaml"),
                                    RunSpec(cycle="nedc", ice_model="thermal")))
    setup = ThermalIceSetup(base.params, base.wall_heat_share, base.geometry, base.oil,
                            ThermalState.uniform(293.15), AMB_K, NO_COLD_START_MEASURES)
    th = ThermalCoupling(setup, 42.7e6)
    th.begin(200.0, 10.0)
    f_hot = 1e-3
    out = th.cold_start_fuel(0.01, f_hot, starts=0)
    share = base.wall_heat_share(200.0, 10.0)
    extra = f_hot * share * (_factor(293.15, 293.15) - 1.0)
    assert out == pytest.approx(f_hot + extra, rel=1e-12)
    assert th.cold_wall_fuel_kg == pytest.approx(extra * 0.01, rel=1e-12)
    assert th.catalyst_heating_fuel_kg == 0.0 and th.enrichment_fuel_kg == 0.0
    th.finish(0.01, 10.0, 0.0)
    acc = th.energy()
    assert abs(acc.residual_share) < 1e-9
