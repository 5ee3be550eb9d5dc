"""Recording volume of one drive cycle at 1 kHz: MDF4 size and finalise time per compression.

Usage:
    PYTHONPATH=. python benchmarks/recording_size.py [--cycle nedc] [--seconds S] [--repeat N]
                                                     [--csv]

1. Simulates the cycle offline (map ICE, golf_gte_p2) and writes every step through the
   worker's ``Recorder`` with the worker's channel set (``ALL_CHANNELS``); the bench
   measurement columns carry the model's counterparts (ICE torque, speed, temperatures, fuel
   flow), the other bench columns NaN, as in a run without an engine on the bench.
2. For each MDF4 compression (0 none, 1 deflate, 2 transposed deflate) finalises a hard-linked
   copy of that journal with ``finalise_journal`` (conversion + verification + journal
   removal, what the worker does after a run) and reports the MDF4 size, the finalise time
   (and the verification share), then the backend's read paths on that file: the whole file
   into a data frame (CSV export) and ``select`` of the replay's channels. ``--repeat N`` runs
   the compressions interleaved N times and reports medians (min-max), so the ratios come
   from the same minutes of a shared machine.
3. ``--csv`` also times the backend's ``write_csv`` on the uncompressed and on the transposed
   deflate file (CSV size too).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from realtime_worker.io.cycle_files import load_cycle
from realtime_worker.io.vehicle_files import DEFAULT_VEHICLE, load_vehicle
from realtime_worker.model.simulation import CHANNEL_INDEX, Simulation
from realtime_worker.runtime.mdf_export import finalise_journal
from realtime_worker.runtime.recorder import JOURNAL_NAME, MDF_NAME, Recorder
from realtime_worker.setup.run_tables import ALL_CHANNELS, N_MODEL

NAN = float("nan")
COMPRESSIONS = {0: "none", 1: "deflate", 2: "transposed deflate"}


def record(run_dir: Path, cycle: str, seconds: float | None) -> tuple[int, float]:
    """Simulate + record; returns (rows, seconds it took)."""
    vp = load_vehicle(DEFAULT_VEHICLE)
    cyc = load_cycle(cycle)
    dt = 0.001
    sim = Simulation(vp, cyc, dt)
    n = round((seconds if seconds is not None else cyc.duration_s) / dt)
    i = CHANNEL_INDEX
    rec = Recorder(run_dir, ALL_CHANNELS, dt, metadata={"cycle": cycle}, queue_rows=20_000)
    rec.start()
    t0 = time.perf_counter()
    n_bench = len(ALL_CHANNELS) - N_MODEL
    for _ in range(n):
        sim.step()
        s = sim.sample
        bench = [NAN] * n_bench
        bench[:6] = (s[i["ice_torque_nm"]], s[i["ice_speed_rad_s"]], -s[i["ice_torque_nm"]],
                     s[i["coolant_temp_k"]], s[i["oil_temp_k"]], s[i["fuel_rate_kg_s"]])
        bench[10:16] = (1.0, 0.0, s[i["ice_speed_rad_s"]], s[i["pedal_accel"]], s[i["ice_on"]],
                        s[i["speed_target_mps"]] - s[i["speed_mps"]])
        bench[16] = s[i["time_s"]]
        if rec.queued * 2 >= rec.queue_rows:
            assert rec.wait_room(rec.queue_rows // 4, 30.0), "writer stuck"
        assert rec.push(s + tuple(bench))
    rec.close(timeout_s=120)
    assert rec.ok, rec.fault
    return n, time.perf_counter() - t0


def read_times(mdf_path: Path) -> tuple[float, float]:
    from asammdf import MDF

    from backend.rerun_bridge import GROUPS

    t0 = time.perf_counter()
    with MDF(mdf_path) as mdf:
        mdf.to_dataframe(time_as_date=False, raw=True)
    t_frame = time.perf_counter() - t0
    wanted = [ch for _, chans in GROUPS.values() for ch in chans]
    t0 = time.perf_counter()
    with MDF(mdf_path) as mdf:
        mdf.select(wanted)
    return t_frame, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cycle", default="nedc")
    ap.add_argument("--seconds", type=float, default=None, help="only the first S s")
    ap.add_argument("--repeat", type=int, default=1, help="interleaved repetitions")
    ap.add_argument("--csv", action="store_true", help="also time the CSV export")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "src"
        rows, t_rec = record(src, a.cycle, a.seconds)
        journal = src / JOURNAL_NAME
        j_mb = journal.stat().st_size / 1e6
        print(f"{a.cycle}: {rows} rows x {len(ALL_CHANNELS)} channels recorded in {t_rec:.1f} s;"
              f" journal {j_mb:.1f} MB")
        times: dict[int, list[tuple[float, float, float, float]]] = {c: [] for c in COMPRESSIONS}
        sizes: dict[int, float] = {}
        for r in range(a.repeat):
            for comp in COMPRESSIONS:
                run = Path(tmp) / f"c{comp}-{r}"
                run.mkdir()
                os.link(journal, run / JOURNAL_NAME)
                t0 = time.perf_counter()
                rep = finalise_journal(run, expected_rows=rows, compression=comp)
                total = time.perf_counter() - t0  # conversion + verification + removal
                assert not rep.journal_kept, rep.journal_kept
                assert not (run / JOURNAL_NAME).exists()
                sizes[comp] = (run / MDF_NAME).stat().st_size / 1e6
                times[comp].append((total, rep.verify_s, *read_times(run / MDF_NAME)))
                if r < a.repeat - 1 or comp not in (0, 2):
                    (run / MDF_NAME).unlink()
        print(f"median (min-max) of {a.repeat} interleaved run(s), seconds:")
        print(f"{'compression':<19} {'MDF4 MB':>7} {'ratio':>5}  {'finalise':>16}  "
              f"{'of it verify':>16}  {'frame read':>16}  {'replay read':>16}")
        for comp, label in COMPRESSIONS.items():
            cols = "  ".join(_med(times[comp], i) for i in range(4))
            print(f"{label:<19} {sizes[comp]:>7.1f} {j_mb / sizes[comp]:>5.2f}  {cols}")
        base = times[0]
        for comp in (1, 2):
            ratios = [statistics.median(x[i] for x in times[comp])
                      / statistics.median(x[i] for x in base) for i in range(4)]
            print(f"{COMPRESSIONS[comp]} / none: finalise x{ratios[0]:.2f}, frame read "
                  f"x{ratios[2]:.2f}, replay read x{ratios[3]:.2f}")
        if a.csv:
            from backend.routers.runs import write_csv

            for comp in (0, 2):
                mdf = Path(tmp) / f"c{comp}-{a.repeat - 1}" / MDF_NAME
                out = mdf.with_name("export.csv")
                t0 = time.perf_counter()
                write_csv(mdf, out)
                print(f"CSV export ({COMPRESSIONS[comp]} MDF4): {time.perf_counter() - t0:.1f} s,"
                      f" {out.stat().st_size / 1e6:.1f} MB")
                out.unlink()


def _med(xs: list[tuple[float, ...]], i: int) -> str:
    v = [x[i] for x in xs]
    return f"{statistics.median(v):6.2f} ({min(v):.2f}-{max(v):.2f})"


if __name__ == "__main__":
    main()
