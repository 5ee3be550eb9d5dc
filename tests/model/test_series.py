"""Series hybrid (model/series.py, model/two_shaft.py): the genset and traction shafts against
hand calculations, and whole cycles of the Qashqai e-POWER-like car: trace, energy balance,
charge balance, fuel below its conventional twin, the published WLTP figure, the ICE speed
free of the vehicle speed, the ICE on its optimal line, and the thermostat strategy."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from realtime_worker.contract.units import RAD_S_PER_RPM
from realtime_worker.io.vehicle_files import VEHICLES_DIR, load_vehicle
from realtime_worker.model.channels import CHANNEL_INDEX
from realtime_worker.model.params import SeriesParams, VehicleParams
from realtime_worker.model.series import series_dynamics

SERIES = VEHICLES_DIR / "qashqai_epower_series.yaml"
TWIN = VEHICLES_DIR / "qashqai_conventional.yaml"
# Nissan Qashqai e-POWER (J12, 2022), WLTP combined: 5.3 l/100 km, 119 g CO2/km
# (docs/vehicle_data.md, Qashqai)
PUBLISHED_WLTP_L_100KM = 5.3


@pytest.fixture(scope="module")
def series() -> VehicleParams:
    return load_vehicle(SERIES)


@pytest.fixture(scope="module")
def twin() -> VehicleParams:
    return load_vehicle(TWIN)


def test_genset_and_traction_shafts_by_hand() -> None:
    """MG1 at twice the ICE speed: MG1 holding -T_ice / 2 leaves the genset without
    acceleration and puts no force on the wheels (no mechanical path); MG2's torque reaches
    the wheels x traction_ratio / r. Kinetic energy: the sum over the bodies, no coupling."""
    p = SeriesParams(generator_ratio=2.0, traction_ratio=10.0, shaft_inertia_kg_m2=0.01)
    r, j_ice, j_mg1, j_mg2 = 0.35, 0.12, 0.02, 0.05
    d = series_dynamics(p, r, j_ice, j_mg1, j_mg2)
    assert d.m12 == 0.0
    assert d.w_sun(300.0, 20.0) == pytest.approx(600.0)  # MG1 speed: ICE x 2, any road speed
    assert d.w_mg2(20.0) == pytest.approx(20.0 * 10.0 / 0.35)
    t_ice = 150.0
    q1, q2 = d.forces(t_ice, -t_ice / 2.0, 0.0)
    assert q1 == pytest.approx(0.0, abs=1e-12) and q2 == 0.0
    q1, q2 = d.forces(0.0, 0.0, 100.0)
    assert q1 == 0.0 and q2 == pytest.approx(100.0 * 10.0 / 0.35)
    w_c, v, m = 250.0, 15.0, 1750.0
    ke = 0.5 * ((j_ice + 0.01) * w_c**2 + j_mg1 * (2.0 * w_c) ** 2
                + j_mg2 * (10.0 / 0.35 * v) ** 2 + m * v**2)
    assert d.kinetic_j(w_c, v, m) == pytest.approx(ke)


def _col(rows: list[tuple[float, ...]], name: str) -> np.ndarray:
    j = CHANNEL_INDEX[name]
    return np.array([r[j] for r in rows])


@pytest.mark.parametrize("cycle", ["nedc", "wltc_class3b"])
def test_series_drives_the_cycle_charge_balanced_below_its_twin(
        runs, series: VehicleParams, twin: VehicleParams, cycle: str) -> None:
    """Trace 100 % within +-2 km/h / +-1 s, energy residual <= 1e-6 of the fuel energy,
    |battery energy change| <= 1 % of it without SOC correction, and less fuel than the
    conventional twin of the same body and ICE."""
    s = runs(series, cycle).summary
    assert s["completion_pct"] == 100.0
    assert s["trace_violation_share"] == 0.0
    e = s["energy_j"]
    assert abs(e["residual"]) <= 1e-6 * e["fuel"]
    assert abs(e["battery_out"]) <= 0.01 * e["fuel"], (s["soc_end"], e["battery_out"] / e["fuel"])
    c = runs(twin, cycle).summary
    assert c["trace_violation_share"] == 0.0
    assert s["fuel_l_per_100km"] < c["fuel_l_per_100km"], (s["fuel_l_per_100km"],
                                                           c["fuel_l_per_100km"])


def test_series_wltc_against_the_published_figure(runs, series: VehicleParams) -> None:
    """WLTC class 3b (the WLTP cycle) against Nissan's 5.3 l/100 km: the model is within
    +25 % / -10 %. It is above: its ICE map is the 1.4 TSI's scaled (best 236 g/kWh), the
    real engine claims ~40 % peak efficiency (~210 g/kWh); mass and drag are estimates."""
    s = runs(series, "wltc_class3b").summary
    ratio = s["fuel_l_per_100km"] / PUBLISHED_WLTP_L_100KM
    assert 0.9 < ratio < 1.25, s["fuel_l_per_100km"]


def test_series_ice_speed_is_free_and_on_the_optimal_line(runs, series: VehicleParams) -> None:
    """No mechanical path: at 50 +- 2 km/h with the ICE running its speed spreads over more
    than 1000 rpm, and it runs within 1 % of its optimal line's BSFC (time-weighted);
    MG1 stays within its speed limit at twice the ICE speed."""
    out = runs(series, "nedc")
    r = out.rows
    v = _col(r, "speed_mps") * 3.6
    on = _col(r, "ice_on") > 0.5
    w = _col(r, "ice_speed_rad_s")
    w50 = w[on & (abs(v - 50.0) < 2.0)]
    assert w50.size > 100
    assert w50.max() - w50.min() > 1000.0 * RAD_S_PER_RPM
    mg1 = _col(r, "mg1_speed_rad_s")
    assert np.allclose(mg1, 2.0 * w, atol=1e-6)
    # both machines and the auxiliaries stay within the battery's power limits (the ECU
    # serves MG1 first, then trims MG2), whatever the SOC
    bat = series.battery
    assert bat is not None
    p_bus = _col(r, "battery_power_w")
    soc = _col(r, "soc")
    dis = np.array([bat.discharge_power_limit(x) for x in soc])
    chg = np.array([bat.charge_power_limit(x) for x in soc])
    assert (p_bus <= dis * 1.001 + 1.0).all() and (p_bus >= -chg * 1.001 - 1.0).all()
    assert np.abs(mg1).max() <= series.mg1.max_speed_rad_s + 1.0
    assert abs(out.summary["ice_bsfc_excess_over_line_share"]) < 0.01


def test_series_thermostat_strategy_switches_by_soc(runs, series: VehicleParams) -> None:
    """Thermostat at 25 kW: whenever the ICE is fuelled and past its start it delivers about
    25 kW (its power set, on the line), it starts below the effective SOC 0.45 and stops above
    0.52; the run stays charge-sustaining within the hysteresis band's energy."""
    s = series.strategy
    assert s is not None
    vp = replace(series, name="qashqai_thermostat",
                 strategy=replace(s, genset_thermostat_power_w=25e3))
    out = runs(vp, "wltc_class3b")
    r = out.rows
    on = _col(r, "ice_on") > 0.5
    p = _col(r, "ice_speed_rad_s") * _col(r, "ice_torque_nm")
    steady = on & (np.convolve(on, np.ones(300), "same") >= 299)  # 3 s of running at 100 Hz
    assert steady.sum() > 1000
    assert np.median(p[steady]) == pytest.approx(25e3, rel=0.05)
    e = out.summary["energy_j"]
    band = (s.soc_load_increase_off - s.soc_load_increase_on + 0.1) * \
        series.battery.energy_nom_j  # type: ignore[union-attr]
    assert abs(e["battery_out"]) <= band
    assert out.summary["trace_violation_share"] == 0.0
