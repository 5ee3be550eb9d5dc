"""BSFC and the optimal operating line (model/ice_lines.py) against an analytic engine, and
the run summary's mean BSFC against the map's bounds."""

from __future__ import annotations

from dataclasses import replace

import pytest

from realtime_worker.model.ice_lines import G_KWH_PER_KG_J, bsfc_g_kwh, optimal_line
from realtime_worker.model.maps import Table1D, Table2D
from realtime_worker.model.params import VehicleParams

C_KG_J = 60e-9  # fuel per unit (T + T0) x w [kg/J]: 216 g/kWh at infinite load
T0_NM = 10.0  # friction-like offset: BSFC = C (1 + T0 / T), best at the highest torque


def _analytic(hev: VehicleParams) -> object:
    """Flat 100 N m full load from idle to max speed, fuel = C (T + T0) w: at a given power
    the lowest BSFC is the highest torque, so the optimal line is the full load (w = P / 100)
    down to the idle speed, and at idle below that."""
    speeds = [50.0, 100.0, 200.0, 400.0, 700.0]
    torques = [0.0, 25.0, 50.0, 75.0, 100.0, 150.0]
    fuel = [[C_KG_J * (t + T0_NM) * w for t in torques] for w in speeds]
    return replace(hev.ice, full_load=Table1D("fl", speeds, [100.0] * len(speeds)),
                   fuel_rate=Table2D("fuel", speeds, torques, fuel),
                   idle_speed_rad_s=100.0, max_speed_rad_s=600.0)


def test_bsfc_of_the_analytic_engine(hev: VehicleParams) -> None:
    ice = _analytic(hev)
    for w, t in ((150.0, 50.0), (300.0, 100.0), (500.0, 25.0)):
        assert bsfc_g_kwh(ice, w, t) == pytest.approx(  # type: ignore[arg-type]
            C_KG_J * (1.0 + T0_NM / t) * G_KWH_PER_KG_J)


def test_optimal_line_of_the_analytic_engine_is_its_full_load(hev: VehicleParams) -> None:
    ice = _analytic(hev)
    line = optimal_line(ice, n_powers=12)  # type: ignore[arg-type]
    assert line[-1][0] == pytest.approx(100.0 * 600.0)  # peak power at max speed
    grid = (600.0 - 100.0) / 199  # the line search's speed step
    for power, w, t in line:
        assert t * w == pytest.approx(power)
        if power >= 100.0 * 100.0:  # above full load at idle: on the full-load curve
            assert w == pytest.approx(power / 100.0, abs=grid)
        else:
            assert w == pytest.approx(100.0)


def test_run_mean_bsfc_lies_above_the_maps_best(runs, hev: VehicleParams,
                                                conv: VehicleParams) -> None:
    """No operating point burns less than the map's best BSFC, so neither mean can; the
    P2 runs its ICE nearer the optimal line than the conventional twin (paper Fig. 5)."""
    best = min(bsfc_g_kwh(hev.ice, w, t) for _, w, t in optimal_line(hev.ice, 80))
    h = runs(hev, "nedc").summary
    c = runs(conv, "nedc").summary
    for s in (h, c):
        assert s["ice_bsfc_time_mean_g_kwh"] >= best
        assert s["ice_bsfc_work_mean_g_kwh"] >= best
    assert h["ice_bsfc_time_mean_g_kwh"] < c["ice_bsfc_time_mean_g_kwh"]
