"""Study throughput on a Dask LocalCluster: the same study with 1 and with 2 worker processes,
points per minute and their ratio (not a test; the issue's target: 2 workers >= 1.7x one).

    python benchmarks/study_throughput.py                 # 40 points, NEDC 0-300 s
    python benchmarks/study_throughput.py --points 200 --slice 0:120

Each run starts its own cluster (start-up is in the figure, as a user sees it) and writes to a
fresh folder (no resume). Run it on a quiet machine: the two workers need two free cores.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from realtime_worker import model_build  # noqa: E402
from realtime_worker.offline.study import Study, run_study  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=40)
    ap.add_argument("--slice", default="0:300", help="NEDC slice start:end in s")
    a = ap.parse_args()
    study = Study.model_validate({
        "name": "throughput", "vehicle": "golf_gte_p2", "cycles": [f"nedc@{a.slice}"],
        "design": {"kind": "latin_hypercube", "samples": a.points, "seed": 7},
        "factors": [{"path": "body.mass_kg", "range": [1450.0, 1800.0]},
                    {"path": "hybridisation.doh", "range": [0.15, 0.55]}]})
    print(f"load average {os.getloadavg()}; {model_build()} model; {a.points} points, "
          f"nedc@{a.slice}")
    rate = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            rows = run_study(study, Path(tmp), workers=workers, progress=False)
            wall = time.perf_counter() - t0
        failed = sum(1 for r in rows if r["error"])
        rate[workers] = a.points / wall * 60.0
        print(f"{workers} worker(s): {wall:.1f} s, {rate[workers]:.1f} points/min, "
              f"{failed} failed")
    print(f"2 workers / 1 worker: {rate[2] / rate[1]:.2f}x")


if __name__ == "__main__":
    main()
