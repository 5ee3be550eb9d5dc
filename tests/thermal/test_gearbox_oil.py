"""Gearbox oil and the cold gearbox's extra loss (model/gearbox_oil.py).

The coefficients are checked against the JRC CO2MPAS gearbox loss equations written out here
by hand (repository JRCSTU/CO2MPAS-TA, gear_box/__init__.py ``_gear_box_torques_in`` and
defaults.py ``get_gear_box_efficiency_constants``, the set without torque converter); the oil
node against its analytic solution and its own energy balance; the vehicle run against the
vehicle's energy account (every booked gearbox loss joule heats the oil).
"""

from __future__ import annotations

import math

import pytest

from realtime_worker.contract.runspec import RunSpec
from realtime_worker.contract.units import RPM_PER_RAD_S
from realtime_worker.io.cycle_files import load_cycle
from realtime_worker.io.vehicle_files import VEHICLES_DIR, load_vehicle, read_vehicle
from realtime_worker.model.gearbox_oil import GearboxOil, GearboxOilParams, GearboxOilSetup
from realtime_worker.model.simulation import CHANNEL_INDEX
from realtime_worker.setup.build import build_simulation, ice_choice

# EA211 1.4 TSI: 250 N m, 110 kW (docs/vehicle_data.md)
T_MAX_NM, P_MAX_W = 250.0, 110e3
P = GearboxOilParams.co2mpas(T_MAX_NM, P_MAX_W)
CONV = VEHICLES_DIR / "golf_tsi_conventional.yaml"


def _co2mpas(temp: str) -> tuple[float, float, float]:
    """gbp00 [N m], gbp10 [N m/rpm], gbp01 [-] for 250 N m (CO2MPAS: m * T_max + q)."""
    q00 = {"hot": -0.29823614099999995, "cold": -0.695884329}[temp]
    q10 = {"hot": -5.15957e-05, "cold": -0.00012958919999999998}[temp]
    gbp01 = {"hot": 0.9895177500000001, "cold": 0.9793688500000001}[temp]
    return (-0.0043233434399999994 * T_MAX_NM + q00, -2.4525999999999996e-06 * T_MAX_NM + q10,
            gbp01)


def _oil(temp_k: float) -> GearboxOil:
    return GearboxOil(GearboxOilSetup(P, temp_k, 296.15))


def test_drive_extra_is_co2mpas_cold_minus_hot_torque_in() -> None:
    """Drive flow at the cold reference (40 degC, weight 1): extra = T_in(cold) - T_in(hot),
    T_in = (T_o - gbp10 n_in - gbp00) / gbp01, for a few torques and speeds."""
    oil = _oil(313.15)
    assert oil.weight() == pytest.approx(1.0)
    for t_nm, w in ((0.0, 100.0), (30.0, 200.0), (120.0, 300.0), (250.0, 500.0)):
        n = w * RPM_PER_RAD_S
        t_in = {k: (t_nm - b * n - a) / c for k, (a, b, c) in
                ((k, _co2mpas(k)) for k in ("hot", "cold"))}
        expected = t_in["cold"] - t_in["hot"]
        assert oil.extra_loss_nm(w, t_nm, 2.0) == pytest.approx(expected, rel=1e-9)
    # hand figure: 30 N m at 2000 rpm -> 0.3142 + 0.4205 + 0.1732 = 0.908 N m
    assert oil.extra_loss_nm(2000.0 / RPM_PER_RAD_S, 30.0, 2.0) == pytest.approx(0.908, abs=5e-4)


def test_coast_extra_is_co2mpas_cold_minus_hot_power_in() -> None:
    """Coast flow (power from the wheels): CO2MPAS P_in = (gbp01 T_out - gbp10 n_out -
    gbp00) omega_out with T_out < 0 at the output shaft. The extra loss power cold - hot,
    carried to the input (divided by omega_in), is the module's coast extra; T_out is taken
    as i x |input torque| (the second-order difference the module docstring names)."""
    oil = _oil(313.15)
    i_gear = 1.3
    for t_in, w_in in ((20.0, 150.0), (80.0, 300.0)):
        w_out = w_in / i_gear
        t_out = -t_in * i_gear
        p_in = {}
        for k in ("hot", "cold"):
            a, b, c = _co2mpas(k)
            p_in[k] = (c * t_out - b * w_out * RPM_PER_RAD_S - a) * w_out
        # less power arrives at the input when cold: the extra loss power
        extra_w = p_in["hot"] - p_in["cold"]
        assert extra_w < 0.0  # P_in is negative (power flows to the input); more negative hot
        assert oil.extra_loss_nm(w_in, -t_in, i_gear) * w_in == pytest.approx(-extra_w,
                                                                                rel=1e-9)


def test_weight_is_co2mpas_linear_interpolation() -> None:
    assert _oil(353.15).weight() == 0.0
    assert _oil(373.15).weight() == 0.0
    assert _oil(333.15).weight() == pytest.approx(0.5)
    assert _oil(293.15).weight() == pytest.approx(1.5)  # extrapolated below 40 degC
    assert _oil(373.15).extra_loss_nm(300.0, 100.0, 1.0) == 0.0
    assert _oil(293.15).extra_loss_nm(0.0, 100.0, 1.0) == 0.0  # input at rest: no loss


def test_heat_capacity_by_hand() -> None:
    """CO2MPAS: 2090 J/(kg K) x 0.25 x 0.57 x (0.4208 x 110 + 60) kg = 31.66 kJ/K."""
    assert P.heat_capacity_j_k == pytest.approx(2090.0 * 0.25 * 0.57 * (0.4208 * 110 + 60),
                                                rel=1e-12)
    assert P.heat_capacity_j_k == pytest.approx(31655.2, abs=0.1)


def test_warm_up_matches_the_analytic_solution_and_conserves_heat() -> None:
    """Constant loss P and vehicle speed: T = T_amb + P/G + (T0 - T_amb - P/G) exp(-G t / C).
    Backward Euler at 1 s against tau = C/G ~ 3500 s: error < 0.1 % of the rise; heat in =
    stored + lost to rounding."""
    amb, t0, loss_w, v = 296.15, 296.15, 500.0, 20.0
    oil = GearboxOil(GearboxOilSetup(P, t0, amb))
    g = P.ambient_w_k + P.ambient_w_k_per_mps * v
    for k in range(1, 3601):
        oil.step(1.0, loss_w, 0.0, v)
        if k in (600, 3600):
            rise = loss_w / g
            exact = amb + rise + (t0 - amb - rise) * math.exp(-g * k / P.heat_capacity_j_k)
            assert oil.temp_k - t0 == pytest.approx(exact - t0, rel=1e-3)
    assert oil.heat_in_j == pytest.approx(oil.stored_j + oil.heat_lost_j, rel=1e-9)
    assert oil.heat_in_j == pytest.approx(loss_w * 3600.0)


def test_bad_parameters_are_refused_with_the_name() -> None:
    with pytest.raises(ValueError, match="heat_capacity_j_k"):
        GearboxOilParams(0.01, 0.4, 1e-4, 0.01, 0.4, 1e-4, heat_capacity_j_k=0.0)
    with pytest.raises(ValueError, match="initial_k"):
        GearboxOilSetup(P, 20.0, 296.15)  # degC given for K
    with pytest.raises(ValueError, match="maximum torque"):
        GearboxOilParams.co2mpas(0.0, 110e3)


def _run(hot: bool, seconds: float) -> tuple:
    vp = load_vehicle(CONV)
    cyc = load_cycle("nedc").slice(0, seconds)
    choice = ice_choice(read_vehicle(CONV),
                        RunSpec(cycle="nedc", ice_model="thermal", hot_start=hot))
    sim, _ = build_simulation(vp, cyc, 0.01, choice)
    i_t = CHANNEL_INDEX["gearbox_oil_temp_k"]
    temps = []
    while not sim.finished:
        sim.step()
        temps.append(sim.sample[i_t])
    return sim, temps


def test_cold_vehicle_run_heats_the_oil_with_every_booked_loss_joule() -> None:
    """Cold NEDC start (23 degC soak), first 400 s: the oil warms monotonically while
    driving, takes up exactly the gearbox loss the vehicle's energy account books, and the
    cold extra is a positive part of it."""
    sim, temps = _run(False, 400.0)
    oil = sim.gearbox_oil
    assert oil is not None and temps[0] == pytest.approx(296.15, abs=0.01)
    assert oil.heat_in_j == pytest.approx(sim.energy.gearbox_loss, rel=1e-12)
    assert 0.0 < oil.extra_loss_j < oil.heat_in_j
    assert oil.heat_in_j == pytest.approx(oil.stored_j + oil.heat_lost_j, rel=1e-9)
    assert temps[-1] > temps[0] + 1.0
    assert abs(sim.energy.residual()) <= 1e-4 * sim.energy.fuel


def test_hot_start_gearbox_stays_near_the_hot_reference() -> None:
    """Hot start: the oil starts at the hot reference (80 degC, CO2MPAS: no extra above it)
    and can cool at most G_max (T - T_amb) t / C in the first 200 s of the NEDC (G_max at
    its 50 km/h: 3 + 0.3 x 13.9 = 7.2 W/K; 57 K; 31.66 kJ/K -> 2.6 K), so the cold weight
    stays <= 2.6/40 and the extra a small share of the loss heat."""
    sim, temps = _run(True, 200.0)
    oil = sim.gearbox_oil
    assert oil is not None and temps[0] == pytest.approx(P.hot_ref_k, abs=0.01)
    g_max = P.ambient_w_k + P.ambient_w_k_per_mps * 50.0 / 3.6
    drop_max = g_max * (P.hot_ref_k - 296.15) * 200.0 / P.heat_capacity_j_k
    assert drop_max == pytest.approx(2.6, abs=0.05)
    assert min(temps) >= P.hot_ref_k - drop_max
    assert oil.extra_loss_j <= drop_max / 40.0 * oil.heat_in_j


def test_map_ice_keeps_the_warm_gearbox() -> None:
    vp = load_vehicle(CONV)
    sim, _ = build_simulation(vp, load_cycle("nedc").slice(0, 30), 0.01,
                              ice_choice(read_vehicle(CONV),
                                         RunSpec(cycle="nedc", ice_model="map")))
    sim.step()
    assert sim.gearbox_oil is None and sim.gearbox.oil is None
    assert math.isnan(sim.sample[CHANNEL_INDEX["gearbox_oil_temp_k"]])


def _conv_doc() -> dict:
    import yaml

    doc: dict = yaml.safe_load(CONV.read_text())
    return doc


def test_vehicle_file_switches_and_tunes_the_gearbox_oil() -> None:
    """gearbox.cold_loss off: warm maps, no oil state (the channel NaN) even with the thermal
    ICE; the heat capacity and cooling terms from the file reach the model."""
    from realtime_worker.io.vehicle_files import parse_vehicle, to_params

    vp = load_vehicle(CONV)
    doc = _conv_doc()
    doc["gearbox"]["cold_loss"] = "off"
    cfg = parse_vehicle(doc)
    sim, _ = build_simulation(vp, load_cycle("nedc").slice(0, 30), 0.01,
                              ice_choice(cfg, RunSpec(cycle="nedc", ice_model="thermal")))
    sim.step()
    assert sim.gearbox_oil is None and sim.thermal is not None
    assert math.isnan(sim.sample[CHANNEL_INDEX["gearbox_oil_temp_k"]])
    doc = _conv_doc()
    doc["gearbox"].update(oil_heat_capacity_j_k=12000.0, oil_ambient_w_k=5.0,
                          oil_ambient_w_k_per_mps=0.5)
    cfg = parse_vehicle(doc)
    sim, _ = build_simulation(to_params(cfg, str(CONV)), load_cycle("nedc").slice(0, 30),
                              0.01, ice_choice(cfg, RunSpec(cycle="nedc", ice_model="thermal")))
    assert sim.gearbox_oil is not None
    p = sim.gearbox_oil.p
    assert (p.heat_capacity_j_k, p.ambient_w_k, p.ambient_w_k_per_mps) == (12000.0, 5.0, 0.5)
    assert p.drive_share == pytest.approx(P.drive_share)  # the CO2MPAS set is unchanged


def test_bad_gearbox_oil_settings_are_refused_naming_the_key() -> None:
    from realtime_worker.io.vehicle_files import VehicleConfigError, parse_vehicle

    for key, bad in (("cold_loss", "maybe"), ("oil_heat_capacity_j_k", 0.0),
                     ("oil_ambient_w_k", -1.0), ("oil_ambient_w_k_per_mps", float("nan"))):
        doc = _conv_doc()
        doc["gearbox"][key] = bad
        with pytest.raises(VehicleConfigError, match=key):
            parse_vehicle(doc)


def test_bare_yaml_off_switches_the_cold_loss_off(tmp_path) -> None:
    """YAML 1.1 reads `cold_loss: off` as the boolean false: taken as "off"."""
    from realtime_worker.io.vehicle_files import read_vehicle

    p = tmp_path / "v.yaml"
    p.write_text(CONV.read_text().replace("  cold_loss: co2mpas\n", "  cold_loss: off\n"))
    assert read_vehicle(p).gearbox.cold_loss == "off"
