"""Cold-start measures of the thermal ICE (ColdStartParams): hand calculations of the fuel
multipliers, and the vehicle at dt = 1 ms against dt = 10 ms on a cold NEDC slice."""

from __future__ import annotations

import math

import pytest

from realtime_worker.contract.runspec import RunSpec
from realtime_worker.io.cycle_files import load_cycle
from realtime_worker.io.vehicle_files import VEHICLES_DIR, load_vehicle, read_vehicle
from realtime_worker.model.ice_thermal import ThermalState
from realtime_worker.model.ice_thermal_link import ThermalCoupling, ThermalIceSetup
from realtime_worker.model.simulation import CHANNEL_INDEX
from realtime_worker.model.thermal_params import (
    NO_COLD_START_MEASURES,
    ColdStartParams,
    EngineGeometry,
)
from realtime_worker.setup.build import build_simulation, ice_choice, thermal_setup

LHV = 42.7e6
CONV = VEHICLES_DIR / "golf_tsi_conventional.yaml"
DEFAULT_CS = ColdStartParams()


def _ice(t0_k: float, cs: ColdStartParams = DEFAULT_CS,
         cat_k: float | None = None) -> ThermalCoupling:
    base = thermal_setup(ice_choice(read_vehicle(CONV), RunSpec(cycle="nedc", ice_model="thermal")))
    setup = ThermalIceSetup(base.params, base.wall_heat_share, base.geometry, base.oil,
                            ThermalState.uniform(t0_k), 296.15, cs,
                            catalyst_initial_k=cat_k)
    return ThermalCoupling(setup, LHV)


def _no_cold_wall(th: ThermalCoupling) -> ThermalCoupling:
    """The unit tests below isolate the ECU measures: walls as in the hot engine."""
    th.engine.wall_factor = 1.0
    return th


def test_fuel_multipliers_by_hand() -> None:
    cs = ColdStartParams()
    th = _no_cold_wall(_ice(293.15))  # 20 degC: full warm-up enrichment, catalyst heating on
    f_hot = 1e-3
    # t = 0, zero load: lambda = 1 - (1 - lambda_cold) - drop (0.70 with the calibrated 0.80 /
    # 0.10); burned = hot / (1 - loss)
    f = th.cold_start_fuel(0.01, f_hot, starts=0)
    assert th.catalyst_heating
    assert th.lambda_ == pytest.approx(1.0 - (1.0 - cs.enrich_lambda_cold)
                                       - cs.post_start_lambda_drop)
    assert th.burned_fuel_kg_s == pytest.approx(f_hot / (1.0 - cs.cat_heating_efficiency_loss))
    assert f == pytest.approx(th.burned_fuel_kg_s / th.lambda_)
    # at t = 20 s: the post-start drop has decayed by e^-t/tau
    t = 0.01
    while t < 20.0 - 1e-9:
        th.cold_start_fuel(0.01, f_hot, starts=0)
        t += 0.01
    f = th.cold_start_fuel(0.01, f_hot, starts=0)
    lam = 1.0 - (1.0 - cs.enrich_lambda_cold) \
        - cs.post_start_lambda_drop * math.exp(-t / cs.post_start_tau_s)
    assert th.lambda_ == pytest.approx(lam, abs=1e-6)
    assert f == pytest.approx(f_hot / (1.0 - cs.cat_heating_efficiency_loss) / lam, rel=1e-4)
    # unfuelled steps cost nothing
    assert th.cold_start_fuel(0.01, 0.0, starts=0) == 0.0 and th.burned_fuel_kg_s == 0.0
    assert th.enrichment_fuel_kg > 0.0 and th.catalyst_heating_fuel_kg > 0.0


@pytest.mark.parametrize("bmep_bar", [0.0, 1.0, 2.5, 4.0, 5.0, 8.0])
def test_catalyst_heating_fades_out_with_load(bmep_bar: float) -> None:
    """The retard is an idle/part-load measure: efficiency loss x (1 - BMEP / limit), none at
    and above the limit (5 bar), whatever the fuel flow (before: the same loss at any load,
    so an HEV loading the cold engine to ~120 kW fuel burned ~48 g extra on FTP Bag 1)."""
    cs = ColdStartParams()
    th = _no_cold_wall(_ice(293.15))
    vd = EngineGeometry().displacement_m3
    torque = bmep_bar * 1e5 * vd / (4.0 * math.pi)
    th.begin(200.0, torque)  # sets this step's load from the previous step's torque
    f_hot = 5e-3
    th.cold_start_fuel(0.01, f_hot, starts=0)
    load = max(0.0, 1.0 - bmep_bar * 1e5 / cs.cat_heating_bmep_limit_pa)
    expect = f_hot / (1.0 - cs.cat_heating_efficiency_loss * load)
    assert th.burned_fuel_kg_s == pytest.approx(expect, rel=1e-9)


def test_catalyst_heating_ends_at_light_off_with_a_ramp() -> None:
    cs = ColdStartParams()
    th = _no_cold_wall(_ice(293.15))
    th.cold_start_fuel(0.01, 1e-3, starts=0)
    assert th.catalyst_heating
    th.catalyst.temp_k = th.catalyst.p.light_off_k + 1.0  # the catalyst has lit off
    th.cold_start_fuel(0.01, 1e-3, starts=0)  # this step notices it, the ramp begins
    n_half = round(0.5 * cs.cat_heating_fade_s / 0.01)
    for _ in range(n_half):
        th.cold_start_fuel(0.01, 1e-3, starts=0)
    # half-way down the ramp: half the loss
    assert th.burned_fuel_kg_s == pytest.approx(
        1e-3 / (1.0 - 0.5 * cs.cat_heating_efficiency_loss), rel=1e-3)
    for _ in range(n_half + 1):
        th.cold_start_fuel(0.01, 1e-3, starts=0)
    assert not th.catalyst_heating and th.burned_fuel_kg_s == pytest.approx(1e-3)


def test_catalyst_heating_has_a_time_limit_when_the_catalyst_stays_cold() -> None:
    """An idling engine may never light the catalyst off (the exhaust leaves the turbine at
    ~320 degC at cold idle): the ECU stops after cat_heating_max_s of fuelled running plus
    the ramp. Cost by hand: full loss over max_s, the mean of the linear ramp over fade_s."""
    cs = ColdStartParams()
    th = _no_cold_wall(_ice(293.15))
    dt = 0.1
    for _ in range(round((cs.cat_heating_max_s + cs.cat_heating_fade_s) / dt) + 2):
        th.cold_start_fuel(dt, 1e-3, starts=0)
        th.catalyst.temp_k = 300.0  # held cold
    assert not th.catalyst_heating
    loss = cs.cat_heating_efficiency_loss
    n = 100
    ramp = sum(1.0 / (1.0 - loss * (1.0 - (k + 0.5) / n)) - 1.0 for k in range(n)) / n
    full = 1.0 / (1.0 - loss) - 1.0
    expect = 1e-3 * (full * cs.cat_heating_max_s + ramp * cs.cat_heating_fade_s)
    assert th.catalyst_heating_fuel_kg == pytest.approx(expect, rel=0.02)


def test_restart_reheats_only_a_cooled_catalyst() -> None:
    """HEV restarts: a catalyst still above light-off - margin is not heated again; one that
    has cooled below it in a long electric phase is (a new phase)."""
    cs = ColdStartParams()
    th = _no_cold_wall(_ice(293.15))
    lo = th.catalyst.p.light_off_k
    th.cold_start_fuel(0.01, 1e-3, starts=1)
    assert th.catalyst_heating and th.cat_heating_phases == 1
    th.catalyst.temp_k = lo + 50.0  # lit
    for _ in range(round(cs.cat_heating_fade_s / 0.01) + 2):
        th.cold_start_fuel(0.01, 1e-3, starts=1)
    assert not th.catalyst_heating
    th.catalyst.temp_k = lo - 0.5 * cs.cat_reheat_margin_k  # cooled a little: still warm
    th.cold_start_fuel(0.01, 1e-3, starts=2)
    assert not th.catalyst_heating and th.cat_heating_phases == 1
    th.catalyst.temp_k = lo - 2.0 * cs.cat_reheat_margin_k  # cooled below the margin
    th.cold_start_fuel(0.01, 1e-3, starts=3)
    assert th.catalyst_heating and th.cat_heating_phases == 2


@pytest.mark.parametrize(("t0_c", "cat_c", "cat", "enrich"), [
    (20.0, None, True, True),  # cold soak: catalyst at the soak temperature
    (50.0, None, True, True),  # a half-warm engine soaked to 50 degC: catalyst cold too
    (85.0, 450.0, False, False),  # hot engine, hot catalyst
    (50.0, 450.0, False, True),  # HEV restart: warm coolant, catalyst still lit
])
def test_measures_depend_on_the_start_temperatures(t0_c: float, cat_c: float | None,
                                                   cat: bool, enrich: bool) -> None:
    """Catalyst heating from the catalyst's temperature, enrichment below enrich_end_k."""
    th = _no_cold_wall(_ice(t0_c + 273.15, cat_k=None if cat_c is None else cat_c + 273.15))
    th.cold_start_fuel(0.01, 1e-3, starts=1)
    assert (th.burned_fuel_kg_s > 1e-3 + 1e-12) is cat
    assert (th.lambda_ < 1.0) is enrich
    hot = _no_cold_wall(_ice(t0_c + 273.15, NO_COLD_START_MEASURES))
    assert hot.cold_start_fuel(0.01, 1e-3, starts=1) == 1e-3


def test_bad_cold_start_params_refused() -> None:
    with pytest.raises(ValueError, match="enrich_lambda_cold"):
        ColdStartParams(enrich_lambda_cold=1.2)
    with pytest.raises(ValueError, match="cat_heating_efficiency_loss"):
        ColdStartParams(cat_heating_efficiency_loss=0.9)
    with pytest.raises(ValueError, match="cat_heating_bmep_limit_pa"):
        ColdStartParams(cat_heating_bmep_limit_pa=0.0)
    with pytest.raises(ValueError, match="cat_reheat_margin_k"):
        ColdStartParams(cat_reheat_margin_k=-1.0)


def _slice_run(dt_s: float) -> tuple[float, float, float, float]:
    cyc = load_cycle("nedc").slice(0, 200)
    sim, _ = build_simulation(load_vehicle(CONV), cyc, dt_s,
                              ice_choice(read_vehicle(CONV),
                                         RunSpec(cycle="nedc", ice_model="thermal")))
    t_max = 0.0
    while not sim.finished:
        sim.step()
        t_max = max(t_max, sim.sample[CHANNEL_INDEX["oil_temp_k"]])
    assert sim.thermal is not None
    s = sim.sample
    return (s[CHANNEL_INDEX["coolant_temp_k"]], s[CHANNEL_INDEX["oil_temp_k"]], sim.fuel_kg,
            sim.thermal.energy().residual_share)


def test_one_ms_step_agrees_with_ten_ms_on_a_cold_nedc_slice() -> None:
    """The whole-cycle tests run at dt = 10 ms; the worker runs 1 kHz. 200 s of a cold NEDC
    (the steepest warm-up and all cold-start measures): coolant and oil within 0.2 K, fuel
    within 0.5 % (the driver and drivetrain differ a little with dt too), both finite and
    conserving energy (network update period 10 ms at both steps)."""
    c1, o1, f1, r1 = _slice_run(0.001)
    c10, o10, f10, r10 = _slice_run(0.01)
    assert all(math.isfinite(x) for x in (c1, o1, f1, c10, o10, f10))
    assert c1 > 296.15 + 5.0  # it warmed up
    assert abs(c1 - c10) < 0.2 and abs(o1 - o10) < 0.2, (c1, c10, o1, o10)
    assert f1 == pytest.approx(f10, rel=5e-3)
    assert r1 <= 1e-3 and r10 <= 1e-3


def test_temperature_channels_thermal_and_nan_otherwise() -> None:
    """coolant_temp_k / oil_temp_k / friction_torque_nm: the thermal ICE's own values in the
    sample; NaN with the map ICE (no engine temperatures in that model)."""
    cyc = load_cycle("nedc").slice(0, 5)
    for model in ("thermal", "map"):
        sim, _ = build_simulation(load_vehicle(CONV), cyc, 0.01,
                                  ice_choice(read_vehicle(CONV),
                                             RunSpec(cycle="nedc", ice_model=model)))
        while not sim.finished:
            sim.step()
        s = sim.sample
        cool, oil, fr = (s[CHANNEL_INDEX[n]] for n in ("coolant_temp_k", "oil_temp_k",
                                                        "friction_torque_nm"))
        if model == "thermal":
            assert sim.thermal is not None
            assert cool == sim.thermal.coolant_temp_k and oil == sim.thermal.oil_temp_k
            assert fr == sim.thermal.friction_nm > 0.0  # idling: rubbing friction > 0
        else:
            assert math.isnan(cool) and math.isnan(oil) and math.isnan(fr)


def test_no_start_before_the_first_fuelled_step_and_clock_runs_while_turning() -> None:
    """HEV: the ICE has not fired yet (counter 0, no fuel): no start, no heating phase, no
    heating flag. Once it runs, the ECU's heating clock counts engine running time, fuelled
    or in overrun (an ICE held at zero torque still ends its heating phase)."""
    cs = ColdStartParams()
    th = _no_cold_wall(_ice(293.15))
    for _ in range(100):  # electric driving: ICE off
        th.cold_start_fuel(0.01, 0.0, starts=0)
    assert th.cat_heating_phases == 0 and not th.catalyst_heating
    th.begin(150.0, 10.0)
    th.cold_start_fuel(0.01, 1e-3, starts=1)  # the first fuelled step of the first start
    assert th.cat_heating_phases == 1 and th.catalyst_heating
    th.begin(150.0, 0.0)  # overrun: turning, unfuelled
    for _ in range(round((cs.cat_heating_max_s + cs.cat_heating_fade_s) / 0.01) + 2):
        th.cold_start_fuel(0.01, 0.0, starts=1)
        th.catalyst.temp_k = 300.0  # still cold
    assert not th.catalyst_heating
    th.cold_start_fuel(0.01, 1e-3, starts=1)  # fuelled again: the phase is over
    assert th.burned_fuel_kg_s == pytest.approx(1e-3) and th.cat_heating_phases == 1
