"""Recorder throughput and MDF4 finalisation time.

Usage:
    PYTHONPATH=. python benchmarks/recorder_throughput.py --seconds 60 --channels 60

1. Writer throughput: queues ``seconds x 1000`` rows of ``channels`` float64 before the
   writer starts, then times the writer draining them to the journal (rows/s, MB/s); the
   1 kHz requirement is 1000 rows/s.
2. Finalisation: times journal -> MDF4 for that journal and extrapolates linearly to an
   1800 s WLTC run (the conversion streams in fixed chunks, so it is linear in rows).
Files go to a temporary directory that is removed afterwards.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from realtime_worker.runtime.recorder import JOURNAL_NAME, Recorder


@dataclass(frozen=True)
class Ch:
    name: str
    unit: str


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--channels", type=int, default=60)
    a = ap.parse_args()
    n = int(a.seconds * 1000)
    chans = [Ch(f"ch{i}", "1") for i in range(a.channels)]
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "bench"
        rec = Recorder(run, chans, dt_s=0.001, queue_rows=n + 1)
        base = tuple(float(i) for i in range(a.channels))
        for k in range(n):
            rec.push((k * 0.001, *base[1:]))
        t0 = time.perf_counter()
        rec.start()
        stats = rec.close(timeout_s=600)
        dt = time.perf_counter() - t0
        size = (run / JOURNAL_NAME).stat().st_size
        print(f"writer: {n} rows x {a.channels} ch in {dt:.2f} s -> {n / dt:,.0f} rows/s, "
              f"{stats.bytes_written / dt / 1e6:.1f} MB/s written; journal {size / 1e6:.1f} MB"
              f" = {size / a.seconds / 1e3:.0f} kB per recorded second; fsyncs {stats.fsyncs}")
        rep = rec.finalise()
        mdf_size = rep.mdf_path.stat().st_size
        per_s = rep.seconds / a.seconds
        print(f"finalise: {rep.rows} rows in {rep.seconds:.2f} s ({per_s * 1e3:.1f} ms per "
              f"recorded second), MDF4 {mdf_size / 1e6:.1f} MB")
        print(f"estimate for 1800 s x {a.channels} ch at 1 kHz: finalise ~{per_s * 1800:.0f} s,"
              f" journal ~{size / a.seconds * 1800 / 1e9:.2f} GB, "
              f"MDF4 ~{mdf_size / a.seconds * 1800 / 1e9:.2f} GB")


if __name__ == "__main__":
    main()
