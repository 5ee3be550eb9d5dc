"""A run without ICE work (electric launch and stop): fuel-based figures that need the ICE's
own efficiency are reported as unknown (None / n/a), never as 0 or "100 % saving", and the
energy balance is judged against the battery energy drawn."""

from __future__ import annotations

from realtime_worker.model.cycles import Cycle
from realtime_worker.model.params import VehicleParams
from realtime_worker.offline.simulate import format_summary, run_cycle


def test_electric_only_run_has_no_soc_corrected_fuel(hev: VehicleParams) -> None:
    # 0 -> 20 km/h in 8 s, cruise, stop: well inside the e-drive limits (15 kW, 60 km/h)
    cyc = Cycle("e_only", [0.0, 2.0, 10.0, 14.0, 20.0, 22.0],
                [0.0, 0.0, 20 / 3.6, 20 / 3.6, 0.0, 0.0])
    s = run_cycle(hev, cyc, 0.001, output_rate_hz=10.0).summary
    assert s["ice_starts"] == 0 and s["fuel_kg"] == 0.0
    assert s["soc_end"] < s["soc_start"]  # the battery drove the car
    assert s["fuel_l_per_100km"] == 0.0
    assert s["fuel_l_per_100km_soc_corrected"] is None
    assert s["soc_correction_eta_chain"] is None
    # drawn from the battery: ~ wheel work / (EM x battery efficiency) + auxiliaries, > 0
    assert s["electric_energy_kwh"] > 0.0
    # conservation holds against the battery energy drawn (the only source in this run)
    assert abs(s["energy_balance_residual_share"]) <= 1e-3
    assert s["energy_j"]["battery_out"] > 0.0
    text = format_summary(s)
    assert "SOC-corrected n/a" in text
