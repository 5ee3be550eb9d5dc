"""hevbench beside FASTSim 3 (NREL): simulation speed of a hybrid on the WLTC (not a test).

    pip install fastsim==3.1.0      # only for this benchmark (pyproject extra "fastsim")
    python benchmarks/fastsim_side_by_side.py [--dt 0.01 0.001] [--repeat 3]

Both simulate the WLTC class 3b at the same time steps in this process, alternating: FASTSim
3's "2016 Toyota Prius Two" (its resource file; a 4th-generation Prius, our power split is a
3rd-generation one) and hevbench's prius3_power_split (compiled model unless
HEVBENCH_PURE_PYTHON=1). Prints cycle-seconds simulated per CPU-second (process time, best of
``--repeat``) for each, and the ratio. The two are different models: FASTSim is quasi-static
forward with its own HEV control, hevbench a dynamic forward model with clutches, driver PID
and the HEV-ECU, so this compares the cost of a simulation, not its results (the fuel of each
is printed beside it). FASTSim is told to allow trace misses (its Prius cannot follow the
WLTC's extra-high phase exactly and would stop with an error). The machine is shared: quote
the ratio, measured in one run.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from realtime_worker import model_build  # noqa: E402
from realtime_worker.io.cycle_files import load_cycle  # noqa: E402
from realtime_worker.io.vehicle_files import load_vehicle, vehicle_path  # noqa: E402
from realtime_worker.offline.simulate import run_cycle  # noqa: E402

CYCLE = "wltc_class3b"
FASTSIM_VEHICLE = "2016_TOYOTA_Prius_Two.yaml"
OURS = "prius3_power_split"
SOC_BALANCE_ITERATIONS = 0  # FASTSim's HEV runs the cycle again until its SOC balances


def fastsim_run(dt_s: float) -> tuple[float, float]:
    """(CPU seconds, fuel l/100 km) of one FASTSim run of the WLTC at ``dt_s``."""
    import fastsim as fsim

    cyc = load_cycle(CYCLE)
    t = np.arange(0.0, cyc.duration_s + 1e-9, dt_s)
    v = np.array([cyc.speed_at(float(x)) for x in t])
    sp = fsim.SimParams.default().to_dict()
    sp["trace_miss_opts"] = "Allow"
    sd = fsim.SimDrive(fsim.Vehicle.from_resource(FASTSIM_VEHICLE),
                       fsim.Cycle.from_dict({"time_seconds": t.tolist(),
                                             "speed_meters_per_second": v.tolist()}),
                       fsim.SimParams.from_dict(sp))
    c0 = time.process_time()
    sd.run()
    cpu = time.process_time() - c0
    hev = sd.to_dict()["veh"]["pt_type"]["HEV"]
    fuel_j = float(hev["fc"]["state"]["energy_fuel_joules"])
    lhv = float(hev["fs"].get("lhv_fuel_joules_per_kilogram", 43.2e6))
    dist_km = float(np.trapezoid(v, t)) / 1000.0
    global SOC_BALANCE_ITERATIONS
    SOC_BALANCE_ITERATIONS = int(hev.get("soc_bal_iters", 0))
    return cpu, fuel_j / lhv / 0.745 / dist_km * 100.0


def ours_run(dt_s: float) -> tuple[float, float]:
    vp = load_vehicle(vehicle_path(OURS))
    c0 = time.process_time()
    s = run_cycle(vp, load_cycle(CYCLE), dt_s, 1.0).summary
    return time.process_time() - c0, float(s["fuel_l_per_100km"])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dt", type=float, nargs="+", default=[0.01, 0.001])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    try:
        import fastsim  # noqa: F401
    except ImportError:
        sys.exit("fastsim is not installed: pip install fastsim==3.1.0 (benchmark only)")
    dur = load_cycle(CYCLE).duration_s
    print(f"{CYCLE} ({dur:.0f} s), hevbench model: {model_build()}; cycle-s per CPU-s, best "
          f"of {args.repeat}")
    print("| dt | FASTSim 3 Prius | hevbench prius3_power_split | FASTSim / hevbench |")
    print("|---|---|---|---|")
    for dt in args.dt:
        fs, us = [], []
        fs_fuel = us_fuel = float("nan")
        for _ in range(args.repeat):  # alternating, so that load changes hit both
            cpu, fs_fuel = fastsim_run(dt)
            fs.append(cpu)
            cpu, us_fuel = ours_run(dt)
            us.append(cpu)
        a, b = dur / min(fs), dur / min(us)
        print(f"| {dt:g} s | {a:,.0f} ({fs_fuel:.2f} l/100 km, {SOC_BALANCE_ITERATIONS} SOC "
              f"balance iterations) | {b:,.0f} ({us_fuel:.2f} l/100 km) | {a / b:.2f} |")


if __name__ == "__main__":
    main()
