"""Decimated reading of a run's MDF4 (backend/traces.py) on an NEDC-sized recording.

Usage:
    PYTHONPATH=. python benchmarks/run_traces.py --seconds 1180 --repeat 5

Writes a recording with the worker's channel set (`ALL_CHANNELS`, float64, dt = 1 ms) through
the worker's own Recorder (journal -> MDF4), then times, each `--repeat` times in this process
(asammdf imported once before):
1. the detail page's traces: 6 channels at 10 Hz (mean, min, max);
2. the comparison's traces: 4 channels at 10 Hz;
3. the decimated CSV's reading: every channel's mean at 10 Hz.
Prints median and p99 per case, the peak RSS of the process and the JSON size of case 1.
Files go to a temporary directory that is removed afterwards.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from backend.routers.runs import PLOT_CHANNELS, _rounded
from backend.traces import decimate, recording_info
from realtime_worker.runtime.recorder import Recorder
from realtime_worker.setup.run_tables import ALL_CHANNELS


def _record(folder: Path, seconds: float) -> Path:
    n = int(seconds * 1000)
    rec = Recorder(folder, ALL_CHANNELS, dt_s=0.001, queue_rows=n + 1)
    rec.start()
    rng = np.random.default_rng(1)
    row = rng.random(len(ALL_CHANNELS))
    for k in range(n):
        row[0] = k * 0.001
        assert rec.push(tuple(row))
    rec.close()
    return rec.finalise().mdf_path


def _time(fn: object, repeat: int) -> tuple[float, float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()  # type: ignore[operator]
        out.append(time.perf_counter() - t0)
    out.sort()
    return statistics.median(out), out[min(len(out) - 1, round(0.99 * (len(out) - 1)))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=1180.0)
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        path = _record(Path(tmp) / "run", a.seconds)
        print(f"recording: {a.seconds:g} s, {len(ALL_CHANNELS)} channels, "
              f"{path.stat().st_size / 1e6:.0f} MB, written in {time.perf_counter() - t0:.0f} s")
        names = [n for n in recording_info(path).channels if n != "time_s"]
        cases = {
            "detail 6 ch 10 Hz": lambda: decimate(path, PLOT_CHANNELS, 10.0),
            "compare 4 ch 10 Hz": lambda: decimate(
                path, ["speed_mps", "soc", "ice_torque_nm", "em_torque_nm"], 10.0),
            f"csv {len(names)} ch 10 Hz mean": lambda: decimate(
                path, names, 10.0, ("mean",), 20_000_000),
        }
        for label, fn in cases.items():
            med, p99 = _time(fn, a.repeat)
            print(f"{label:>24}: median {med:.2f} s, p99 {p99:.2f} s ({a.repeat} runs)")
        d = decimate(path, PLOT_CHANNELS, 10.0)
        body = {n: {s: _rounded(d.stats[s][n]) for s in d.stats} for n in d.channels}
        print(f"detail traces JSON: {len(json.dumps(body)) / 1e6:.1f} MB for "
              f"{len(d.time_s)} buckets x {len(d.channels)} channels")
    print(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB "
          "(includes the recording's pages asammdf maps)")


if __name__ == "__main__":
    main()
