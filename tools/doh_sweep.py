"""Degree-of-hybridisation sweep of a hybrid vehicle file on one drive cycle (offline).

    python tools/doh_sweep.py --cycle nedc --doh 0.1 0.2 0.3 0.4 0.5 --out data/doh_sweep

Each DoH runs the vehicle with ``hybridisation: {doh: X, keep: ..., battery: ...}`` added to
its file (realtime_worker/model/sizing.py has the formulas), at dt 1 ms, in parallel
processes. Writes doh_sweep.csv (one row per DoH: powers, battery, fuel uncorrected and
SOC-corrected, SOC end, battery energy change as a share of the fuel energy, trace error,
energy residual) and doh_sweep.png (fuel over DoH).
"""

from __future__ import annotations

import argparse
import csv
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from realtime_worker.io.cycle_files import load_cycle  # noqa: E402
from realtime_worker.io.vehicle_files import (  # noqa: E402
    DEFAULT_VEHICLE,
    parse_vehicle,
    read_vehicle,
    to_params,
)
from realtime_worker.model import sizing  # noqa: E402
from realtime_worker.offline.simulate import run_cycle  # noqa: E402


def one(vehicle: str, cycle: str, doh: float, keep: str, battery: str) -> dict[str, Any]:
    d = read_vehicle(vehicle).model_dump()
    d["hybridisation"] = {"doh": doh, "keep": keep, "battery": battery}
    vp = to_params(parse_vehicle(d, vehicle))
    assert vp.em is not None and vp.battery is not None
    s = run_cycle(vp, load_cycle(cycle), 0.001).summary
    e = s["energy_j"]
    return {
        "doh": doh,
        "p_em_kw": sizing.em_power_w(vp.em) / 1e3,
        "p_ice_kw": sizing.ice_power_w(vp.ice) / 1e3,
        "battery_kwh": vp.battery.energy_nom_j / 3.6e6,
        "fuel_l_per_100km": s["fuel_l_per_100km"],
        "fuel_l_per_100km_soc_corrected": s["fuel_l_per_100km_soc_corrected"],
        "soc_end": s["soc_end"],
        "battery_change_share_of_fuel": -e["battery_out"] / e["fuel"],
        "speed_error_max_kmh": s["speed_error_max_kmh"],
        "energy_balance_residual_share": s["energy_balance_residual_share"],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vehicle", default=str(DEFAULT_VEHICLE), help="hybrid vehicle YAML")
    ap.add_argument("--cycle", default="nedc")
    ap.add_argument("--doh", type=float, nargs="+", default=[0.1, 0.2, 0.3, 0.4, 0.5])
    ap.add_argument("--keep", choices=["ice_power", "total_power"], default="ice_power")
    ap.add_argument("--battery", choices=["scale", "keep"], default="scale")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("data/doh_sweep"))
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(a.workers) as pool:
        rows = list(pool.map(one, *zip(*[(a.vehicle, a.cycle, x, a.keep, a.battery)
                                         for x in a.doh], strict=True)))
    with open(a.out / "doh_sweep.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    for r in rows:
        print(" ".join(f"{k} {v:.4g}" for k, v in r.items()))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    x = [r["doh"] for r in rows]
    ax.plot(x, [r["fuel_l_per_100km"] for r in rows], "o-", label="fuel")
    ax.plot(x, [r["fuel_l_per_100km_soc_corrected"] for r in rows], "s--",
            label="fuel, SOC-corrected")
    ax.set_xlabel("degree of hybridisation P_EM / (P_EM + P_ICE)")
    ax.set_ylabel("l/100 km")
    ax.set_title(f"{Path(a.vehicle).stem} on {a.cycle}: keep {a.keep}, battery {a.battery}")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(a.out / "doh_sweep.png", dpi=120)
    print(f"results in {a.out}/ (doh_sweep.csv, doh_sweep.png)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
