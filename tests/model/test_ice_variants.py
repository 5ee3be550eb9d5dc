"""Every ICE variant is a real ``model.ice.Ice`` and behaves as its own physics says."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from realtime_worker.contract.runspec import RunSpec
from realtime_worker.model.channels import Sample
from realtime_worker.model.energy import Energy
from realtime_worker.model.ice import HOT_REFERENCE_K, Ice, IceKind, IceState, MapIce, MeasuredIce
from realtime_worker.model.ice_thermal_link import ThermalIce
from realtime_worker.model.params import VehicleParams
from realtime_worker.setup.build import ice_choice, thermal_setup

DT = 0.001


def _fire(ice: Ice, w: float, target: float, steps: int) -> None:
    for _ in range(steps):
        ice.step(DT, w, target, True)


def test_map_ice_follows_its_target_through_the_lags(hev: VehicleParams) -> None:
    ice = MapIce(hev.ice)
    assert isinstance(ice, Ice) and ice.kind is IceKind.MAP
    w = 2000.0 * math.pi / 30.0
    _fire(ice, w, 80.0, 5000)  # 5 s: every lag (< 1 s) has settled
    assert ice.state is IceState.RUNNING and ice.starts == 1
    assert ice.torque_nm == pytest.approx(80.0, rel=1e-6)
    assert ice.fuel_rate_kg_s == pytest.approx(hev.ice.fuel_rate(w, ice.torque_nm))
    assert math.isnan(ice.coolant_temp_k) and not ice.catalyst_heating


def test_measured_ice_takes_the_bench_values_and_counts_starts(hev: VehicleParams) -> None:
    ice = MeasuredIce(hev.ice)
    assert isinstance(ice, Ice) and ice.kind is IceKind.BENCH
    fire = hev.ice.firing_speed_rad_s
    ice.measure(-12.0, 0.0)
    ice.step(DT, 0.5 * fire, 50.0, True)  # cranked below the firing speed
    assert ice.state is IceState.CRANKING and ice.starts == 0
    ice.measure(55.0, 0.0011)
    ice.step(DT, fire, 50.0, True)
    assert ice.state is IceState.RUNNING and ice.starts == 1
    assert (ice.torque_nm, ice.fuel_rate_kg_s) == (55.0, 0.0011)
    ice.measure_temperatures(301.0, 305.0)
    assert (ice.coolant_temp_k, ice.oil_temp_k) == (301.0, 305.0)
    ice.step(DT, fire, 0.0, False)
    assert ice.state is IceState.OFF


def test_thermal_ice_burns_the_cold_friction_and_delivers_the_target(
        hev: VehicleParams) -> None:
    setup = thermal_setup(ice_choice(
        None, RunSpec(cycle="nedc", ice_model="thermal", start_temp_c=0.0)))
    cold = ThermalIce(hev.ice, setup)
    hot = MapIce(hev.ice)
    assert isinstance(cold, Ice) and cold.kind is IceKind.THERMAL
    assert cold.coolant_temp_k == pytest.approx(273.15) and 273.15 < HOT_REFERENCE_K
    w = 1500.0 * math.pi / 30.0
    e = Energy()
    for _ in range(3000):  # 3 s: lags settled, the engine still cold
        cold.step(DT, w, 60.0, True)
        hot.step(DT, w, 60.0, True)
        cold.finish(DT, w, 10.0, e)
    d_fr = cold.link.d_friction_nm
    assert d_fr > 0.0  # cold oil: more rubbing friction than at the hot reference
    # the torque structure compensates its own friction: the effective torque is the target
    assert cold.torque_nm == pytest.approx(60.0, rel=1e-4)
    # ... and the extra friction is burned: at least the hot map's fuel for target + dT_fr
    assert cold.fuel_rate_kg_s >= hev.ice.fuel_rate(w, 60.0 + d_fr) * (1.0 - 1e-9)
    assert cold.fuel_rate_kg_s > hot.fuel_rate_kg_s
    # the friction above the hot reference is booked as work at the mean crank speed
    assert e.ice_friction_extra == pytest.approx(d_fr * w * 3.0, rel=0.05)
    row = Sample()
    cold.write(row)
    assert row.coolant_temp_k == cold.coolant_temp_k and row.friction_torque_nm > 0.0


def test_fmu_ice_steps_the_fmu_with_this_steps_target(hev: VehicleParams,
                                                      tmp_path: Path) -> None:
    pytest.importorskip("fmpy")
    builder = pytest.importorskip("pythonfmu.builder")
    from realtime_worker.io.fmu_ice import FmuEngine, FmuIce, FmuMapping
    from tests.thermal.test_fmu_ice import ETA, FMU_SOURCE, FULL_LOAD_NM, GOOD, LHV_J_KG

    src = tmp_path / "toy_engine.py"
    src.write_text(FMU_SOURCE)
    path = Path(builder.FmuBuilder.build_FMU(src, dest=tmp_path))
    ice = FmuEngine(hev.ice, FmuIce(path, FmuMapping.model_validate(GOOD)), uses_pedal=False)
    try:
        assert isinstance(ice, Ice) and ice.kind is IceKind.FMU
        w = hev.ice.firing_speed_rad_s + 100.0
        ice.step(DT, w, 120.0, True)  # the toy: torque = min(demand, full load)
        assert ice.state is IceState.RUNNING and ice.starts == 1
        assert ice.torque_nm == pytest.approx(min(120.0, FULL_LOAD_NM))
        assert ice.fuel_rate_kg_s == pytest.approx(120.0 * w / (ETA * LHV_J_KG))
        ice.step(DT, w, 120.0, False)  # off: unfuelled, dragged by the motoring curve
        assert ice.state is IceState.OFF and ice.fuel_rate_kg_s == 0.0
        assert ice.torque_nm == pytest.approx(-hev.ice.friction(w))
        assert ice.cost()["steps"] == 2
    finally:
        ice.close()
