"""Peak memory of the full-rate CSV export: the chunked writer (`backend.routers.runs.write_csv`)
against converting the whole recording at once (what the export did before).

Real parts: an MDF4 written by the worker's Recorder (1 kHz, `--channels` float channels,
`--seconds` of model time), asammdf and pandas as the backend uses them. Each export runs in
its own child process and reports its peak RSS (VmHWM), minus the child's RSS before it
opened the recording.
Run: PYTHONPATH=. python benchmarks/backend_csv_export_memory.py [--seconds 300] [--channels 30]
     [--recording data/runs/<run_id>/recording.mf4]  (an existing recording instead)
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Ch:
    name: str
    unit: str
    value_texts: tuple[tuple[int, str], ...] = ()


def record(folder: Path, seconds: float, channels: int) -> Path:
    from realtime_worker.runtime.recorder import Recorder

    rows = int(seconds * 1000)
    rec = Recorder(folder, [Ch("time_s", "s")] + [Ch(f"ch{i}", "1") for i in range(channels)],
                   dt_s=0.001, queue_rows=rows + 10)
    rec.start()
    rng = np.random.default_rng(1)
    block = rng.standard_normal((1000, channels))
    for k in range(rows):
        while not rec.push((k * 0.001, *block[k % 1000])):
            time.sleep(0.001)
    rec.close()
    rec.finalise()
    return folder / "recording.mf4"


def _status_mb(field: str) -> float:
    with open("/proc/self/status") as f:
        kb = next(int(line.split()[1]) for line in f if line.startswith(f"{field}:"))
    return kb / 1024


def child(kind: str, mf4: Path, out: Path) -> None:
    import asammdf  # noqa: F401  (imports counted in the baseline)
    import pandas  # noqa: F401

    from backend.routers import runs

    base = _status_mb("VmRSS")
    if kind == "chunked":
        runs.write_csv(mf4, out)
    else:
        from asammdf import MDF

        with MDF(mf4) as mdf:
            frame = mdf.to_dataframe(time_as_date=False, raw=True)
        frame.to_csv(out, index_label="time_s [s]", float_format=runs.CSV_FLOAT_FORMAT)
    # VmHWM, not ru_maxrss: Linux carries ru_maxrss over fork + exec from the parent
    peak = _status_mb("VmHWM")
    print(f"{peak - base:.0f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=300.0)
    ap.add_argument("--channels", type=int, default=30)
    ap.add_argument("--recording", type=Path, help="measure this MDF4 instead of a new one")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child[0], Path(args.child[1]), Path(args.child[2]))
        return
    with tempfile.TemporaryDirectory(prefix="hevbench-csvmem-") as tmp:
        mf4 = args.recording or record(Path(tmp) / "run", args.seconds, args.channels)
        from backend.traces import recording_info

        info = recording_info(mf4)
        seconds = info.duration_s
        print(f"recording: {seconds:g} s at {1 / info.dt_s:g} Hz, {len(info.channels)} "
              f"channels, {mf4.stat().st_size / 1e6:.0f} MB MDF4")
        for kind in ("whole", "chunked"):
            out = Path(tmp) / f"{kind}.csv"
            mb = float(subprocess.run([sys.executable, __file__, "--child", kind, str(mf4),
                                       str(out)], check=True, capture_output=True,
                                      text=True).stdout.split()[-1])
            print(f"{kind:8s} export: peak +{mb:.0f} MB ({mb / seconds:.2f} MB per "
                  f"recorded s), CSV {out.stat().st_size / 1e6:.0f} MB")


if __name__ == "__main__":
    main()
