"""Degree of hybridisation (model/sizing.py, the vehicle file's ``hybridisation`` section):
peak powers and DoH against the published ratings, the scaling formulas against hand values,
and the vehicle-file path with its errors."""

from __future__ import annotations

from typing import Any

import pytest

from realtime_worker.io.vehicle_files import (
    DEFAULT_VEHICLE,
    VEHICLES_DIR,
    VehicleConfigError,
    parse_vehicle,
    read_vehicle,
    to_params,
)
from realtime_worker.model import sizing
from realtime_worker.model.params import VehicleParams

P_EM_W = 75e3  # Golf GTE: EM 75 kW, 1.4 TSI 110 kW (VW press data, docs/vehicle_data.md)
P_ICE_W = 110e3


def _with(doh: float, **extra: Any) -> VehicleParams:
    d = read_vehicle(DEFAULT_VEHICLE).model_dump()
    d["hybridisation"] = {"doh": doh, **extra}
    return to_params(parse_vehicle(d, "test"))


def test_default_p2_has_the_doh_of_its_ratings(hev: VehicleParams) -> None:
    assert hev.em is not None
    assert sizing.em_power_w(hev.em) == pytest.approx(P_EM_W, rel=1e-3)
    assert sizing.ice_power_w(hev.ice) == pytest.approx(P_ICE_W, rel=1e-3)
    assert sizing.degree_of_hybridisation(hev.em, hev.ice) == pytest.approx(75 / 185, rel=1e-3)


def test_mild_p2_keeps_the_ice_and_sizes_em_and_battery(hev: VehicleParams) -> None:
    """DoH 0.2 with the ICE kept: P_EM = 0.2 / 0.8 x 110 kW = 27.5 kW, s = 27.5 / 75; the
    battery follows: 8.7 kWh x s = 3.19 kWh, power limits x s; torque x s at every speed and
    the same efficiency at the same relative torque; the strategy's electric-driving and
    load-increase power limits x s."""
    assert hev.em is not None and hev.battery is not None
    vp = _with(0.2)
    assert vp.em is not None and vp.battery is not None
    s = 27.5e3 / P_EM_W
    assert sizing.em_power_w(vp.em) == pytest.approx(27.5e3, rel=1e-3)
    assert sizing.degree_of_hybridisation(vp.em, vp.ice) == pytest.approx(0.2, rel=1e-3)
    assert vp.ice.full_load.y == hev.ice.full_load.y and vp.ice.fuel_rate.z == hev.ice.fuel_rate.z
    assert vp.battery.energy_nom_j == pytest.approx(8.7 * 3.6e6 * s)
    for soc in (0.2, 0.5, 0.8):
        assert vp.battery.charge_power_limit(soc) == pytest.approx(
            s * hev.battery.charge_power_limit(soc))
        assert vp.battery.discharge_power_limit(soc) == pytest.approx(
            s * hev.battery.discharge_power_limit(soc))
    for w in (50.0, 300.0, 600.0):
        assert vp.em.torque_limit(w) == pytest.approx(s * hev.em.torque_limit(w))
        for t in (20.0, 100.0, 250.0):
            assert vp.em.eff_motor(w, s * t) == pytest.approx(hev.em.eff_motor(w, t))
            assert vp.em.eff_generator(w, s * t) == pytest.approx(hev.em.eff_generator(w, t))
    assert vp.em.inertia_kg_m2 == pytest.approx(s * hev.em.inertia_kg_m2)
    assert vp.em.max_speed_rad_s == hev.em.max_speed_rad_s
    assert vp.strategy is not None and hev.strategy is not None
    assert vp.strategy.e_drive_power_max_w == pytest.approx(s * hev.strategy.e_drive_power_max_w)
    assert vp.strategy.load_increase_power_max_w == pytest.approx(
        s * hev.strategy.load_increase_power_max_w)
    assert vp.strategy.start_reserve_nm == hev.strategy.start_reserve_nm


def test_total_power_kept_shrinks_the_ice_at_the_same_bsfc(hev: VehicleParams) -> None:
    """DoH 0.5 with P_EM + P_ICE = 185 kW kept: EM 92.5 kW, ICE 92.5 kW (s_ice = 92.5 / 110);
    the ICE's fuel per work at the same relative load is unchanged (Willans scaling), the
    battery stays as it is when told to."""
    assert hev.battery is not None
    vp = _with(0.5, keep="total_power", battery="keep")
    assert vp.em is not None and vp.battery is not None
    s_ice = 92.5e3 / P_ICE_W
    assert sizing.em_power_w(vp.em) == pytest.approx(92.5e3, rel=1e-3)
    assert sizing.ice_power_w(vp.ice) == pytest.approx(92.5e3, rel=1e-3)
    assert vp.ice.displacement_m3 == pytest.approx(s_ice * hev.ice.displacement_m3)
    for w in (150.0, 300.0, 500.0):
        for t in (30.0, 100.0, 200.0):
            bsfc = hev.ice.fuel_rate(w, t) / (t * w)
            assert vp.ice.fuel_rate(w, s_ice * t) / (s_ice * t * w) == pytest.approx(bsfc)
        assert vp.ice.friction(w) == pytest.approx(s_ice * hev.ice.friction(w))
    assert vp.battery.energy_nom_j == hev.battery.energy_nom_j
    assert vp.battery.charge_power_limit.y == hev.battery.charge_power_limit.y


@pytest.mark.parametrize(("section", "says"), [
    ({"doh": 1.2}, "hybridisation.doh"),
    ({"doh": 0.3, "keep": "em_power"}, "hybridisation.keep"),
    ({"doh": 0.3, "scale": 2}, "hybridisation.scale: unknown key"),
])
def test_bad_hybridisation_section_is_named(section: dict[str, Any], says: str) -> None:
    d = read_vehicle(DEFAULT_VEHICLE).model_dump()
    d["hybridisation"] = section
    with pytest.raises(VehicleConfigError, match=says.replace(".", r"\.")):
        parse_vehicle(d, "test")


def test_conventional_vehicle_refuses_a_hybridisation_section() -> None:
    d = read_vehicle(VEHICLES_DIR / "golf_tsi_conventional.yaml").model_dump()
    d["hybridisation"] = {"doh": 0.2}
    with pytest.raises(VehicleConfigError, match="hybridisation"):
        parse_vehicle(d, "test")


def test_doh_sweep_tool_writes_its_table_and_plot(tmp_path: Any) -> None:
    """tools/doh_sweep.py as a user runs it (a short urban trace, two DoH values): one row
    per DoH with the EM power it asked for, and the plot."""
    import csv
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parents[2]
    cycle = tmp_path / "short.csv"
    cycle.write_text("time_s,speed_kmh\n0,0\n2,0\n12,40\n22,40\n30,0\n32,0\n")
    r = subprocess.run([sys.executable, str(repo / "tools/doh_sweep.py"), "--cycle", str(cycle),
                        "--doh", "0.15", "0.4", "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = list(csv.DictReader(open(tmp_path / "out" / "doh_sweep.csv")))
    assert [float(x["doh"]) for x in rows] == [0.15, 0.4]
    for x in rows:  # P_EM = DoH / (1 - DoH) x 110 kW with the ICE kept
        d = float(x["doh"])
        assert float(x["p_em_kw"]) == pytest.approx(d / (1 - d) * 110.0, rel=1e-3)
        assert abs(float(x["energy_balance_residual_share"])) < 1e-6
    assert (tmp_path / "out" / "doh_sweep.png").stat().st_size > 10_000
