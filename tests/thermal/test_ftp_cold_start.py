"""Cold-start fuel penalty on FTP Bag 1 against Taylor & Stewart, SAE 2001-01-0221.

The published figure (abstract, SAE Mobilus page of 2001-01-0221, read 2026-12-13): from a
large set of Canadian and U.S. government emission-test data, "at 24 degC test ambient, a 20 %
increase in fuel use is measured in the 'cold' Bag 1 driving compared with the 'hot' Bag 3",
rising linearly to 40-80 % at -6.7 degC. Bag 1 and Bag 3 are the same 505 s UDDS trace (FTP-75
cold-transient and hot-transient phases), so the comparison here is the first 505 s of the
built-in ``ftp75`` cycle from a 24 degC soak (ambient 24 degC) against the same trace from the
warmed-up state (``hot_start``).

This figure is the CALIBRATION target of ``ColdStartParams`` (docs/thermal_model.md,
"Cold-start measures"): this test guards the calibration, it is not an independent
validation (that is the 5 km test in test_vehicle_thermal.py against a second source).

dt = 10 ms like the other whole-cycle thermal tests: tests/thermal/test_cold_start.py checks
1 ms against 10 ms on the first 200 s of a cold NEDC (coolant 0.03 K, fuel 0.2 % apart, the
steepest part of the warm-up with all cold-start measures active).
"""

from __future__ import annotations

import math
from dataclasses import replace

from realtime_worker.contract.runspec import RunSpec
from realtime_worker.io.cycle_files import load_cycle
from realtime_worker.io.vehicle_files import VEHICLES_DIR, load_vehicle, read_vehicle
from realtime_worker.model.simulation import Simulation
from realtime_worker.setup.build import build_simulation, ice_choice

DT_S = 0.01
CONV = VEHICLES_DIR / "golf_tsi_conventional.yaml"
BAG_S = 505.0  # UDDS cold-transient phase = FTP Bag 1 (and Bag 3, driven hot)
SOAK_C = 24.0  # Taylor & Stewart's test ambient
TAYLOR_STEWART_PENALTY = 0.20

# Band 0.20 x (1 -/+ 1/3) = 0.133 .. 0.267. Why: the abstract gives a fleet average without a
# spread at 24 degC; the only spread it states is at -6.7 degC, "40-80 %", i.e. 60 % -/+ 1/3.
# The same relative spread is assumed at 24 degC (a single car, here a synthetic Golf TSI, is
# one member of such a fleet, not its mean). Known biases, both small and stated rather than
# corrected: the paper's hot Bag 3 follows a 10 min hot soak (slightly cooled engine) while the
# model's hot run starts fully warmed up, which makes the model's penalty a little larger than
# a true Bag 1 / Bag 3 ratio; the fleet is 1990s port-injected, mostly automatic cars, whose
# cold transmission losses the model does not have (its engine measures carry them, see
# thermal_params.ColdStartParams).
BAND = (TAYLOR_STEWART_PENALTY * (1.0 - 1.0 / 3.0), TAYLOR_STEWART_PENALTY * (1.0 + 1.0 / 3.0))


def _bag1(hot: bool) -> Simulation:
    choice = ice_choice(read_vehicle(CONV),
                        RunSpec(cycle="nedc", ice_model="thermal", hot_start=hot,
                                start_temp_c=None if hot else SOAK_C))
    choice = replace(choice, ambient_k=SOAK_C + 273.15)
    sim, _ = build_simulation(load_vehicle(CONV), load_cycle("ftp75").slice(0.0, BAG_S), DT_S,
                              choice)
    while not sim.finished:
        sim.step()
    return sim


def test_ftp_bag1_cold_vs_hot_fuel_penalty_against_taylor_stewart() -> None:
    """Conventional Golf TSI twin, engine always on. Measured (session 4, with the cold
    gearbox of model/gearbox_oil.py): +16.7 % (285.6 g cold, 244.7 g hot; of the 40.9 g
    extra: enrichment 23.7 g, catalyst heating 2.6 g, cold-wall heat loss 2.5 g, the cold
    gearbox ~6 g (91 kJ above the warm loss maps; oil 24 -> 32 degC), cold friction ~6.5 g;
    light-off at 43 s). Session 3, without the gearbox: +14.3 %. Before the catalyst model
    and the load limit of the retard (session 3) it was +18.3 % with 12.6 g of catalyst
    heating, most of it retard at loads where a production ECU no longer heats; the
    ColdStartParams magnitudes were not moved again to make up for it (docs/thermal_model.md,
    "Catalyst and catalyst heating")."""
    cold, hot = _bag1(hot=False), _bag1(hot=True)
    assert cold.thermal is not None and hot.thermal is not None
    # the same trace was driven: distances agree (the driver follows it in both runs)
    assert abs(cold.distance_m - hot.distance_m) < 5.0
    assert 5700.0 < hot.distance_m < 5850.0  # UDDS bag 1: 3.59 mi = 5.78 km
    penalty = cold.fuel_kg / hot.fuel_kg - 1.0
    assert BAND[0] <= penalty <= BAND[1], penalty
    # composition: every mechanism contributes, none is the whole story
    th = cold.thermal
    enrich, cat, wall = th.enrichment_fuel_kg, th.catalyst_heating_fuel_kg, th.cold_wall_fuel_kg
    friction_part = cold.fuel_kg - hot.fuel_kg - enrich - cat - wall  # + the cold gearbox
    assert enrich > 0.0 and cat > 0.0 and wall > 0.0 and friction_part > 0.0
    assert cold.gearbox_oil is not None and cold.gearbox_oil.extra_loss_j > 0.0
    # the catalyst lit off during the first hill (exhaust of the first accelerations) and
    # the heating ended with it: one phase, within the ECU's time limit + ramp of fuelled time
    assert 20.0 < th.light_off_s < 90.0 and th.cat_heating_phases == 1
    assert hot.thermal.enrichment_fuel_kg == 0.0 and hot.thermal.catalyst_heating_fuel_kg == 0.0
    assert hot.thermal.cat_heating_phases == 0  # the warmed-up catalyst is lit ...
    assert math.isnan(hot.thermal.light_off_s)  # ... from the start: no light-off event
    # after 505 s the engine is still below its hot state (the reason Bag 2/3 are cheaper)
    assert cold.thermal.coolant_temp_k < hot.thermal.coolant_temp_k
