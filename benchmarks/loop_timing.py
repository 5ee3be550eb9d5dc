"""Wake-up lateness of the 1 kHz loop with an empty (or busy) step, with and without SCHED_FIFO.

Usage:
    PYTHONPATH=. python benchmarks/loop_timing.py --seconds 20 [--busy-us 20] [--gc]
        [--recorder]

Runs the loop twice (normal scheduler, then SCHED_FIFO + affinity + mlockall) for the given
seconds each and prints lateness p50/p99/p99.9/max, the histogram and the >100 us / >1 ms
counts. ``--gc`` also times a full ``gc.collect()`` with the worker's library stack imported,
before and after ``gc.freeze()``. ``--recorder`` makes the step push a 60-channel row into a
:class:`Recorder` whose writer thread runs in the same process (the GIL question);
``--switch-interval`` sets ``sys.setswitchinterval`` for the run. Run it with no other heavy
process on the machine (check ``uptime``): the figures are about the machine, not the code.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import tempfile
import time
from array import array
from dataclasses import dataclass
from pathlib import Path

from realtime_worker.contract import Pace
from realtime_worker.runtime.loop import (
    LATENESS_LABELS,
    Loop,
    LoopConfig,
    RealtimeConfig,
    setup_realtime,
    teardown_realtime,
)
from realtime_worker.runtime.recorder import Recorder


@dataclass(frozen=True)
class _Ch:
    name: str
    unit: str


def _busy_step(busy_ns: int, rec: Recorder | None):  # type: ignore[no-untyped-def]
    now = time.monotonic_ns
    row = tuple(float(i) for i in range(60))

    def step(k: int, t_s: float, period_s: float) -> None:
        if rec is not None:
            rec.push(row)
        if busy_ns:
            end = now() + busy_ns
            while now() < end:
                pass

    return step


def _steal_ms() -> float:
    """Time the hypervisor ran something else while our vCPUs wanted to run (all CPUs)."""
    with open("/proc/stat") as f:
        fields = f.readline().split()
    return int(fields[8]) * 1000 / os.sysconf("SC_CLK_TCK")


def run_once(seconds: float, busy_us: float, fifo: bool, recorder: bool,
             switch_interval_s: float) -> dict[str, float]:
    n = int(seconds * 1000)
    tmp = tempfile.TemporaryDirectory()
    rec = None
    if recorder:
        rec = Recorder(Path(tmp.name) / "r", [_Ch(f"c{i}", "1") for i in range(60)], 0.001)
        rec.start()
    trace = array("q", [0] * n)
    rt = RealtimeConfig(
        cpu_affinity=(1,) if fifo else None, sched_fifo=fifo, lock_memory=fifo, gc_freeze=True,
        switch_interval_s=switch_interval_s,
    )
    session = setup_realtime(rt)
    loop = Loop(
        _busy_step(int(busy_us * 1000), rec),
        LoopConfig(dt_s=0.001, mode=Pace.REALTIME, realtime=rt), lateness_trace=trace,
    )
    steal0 = _steal_ms()
    try:
        snap = loop.run(max_steps=n)
    finally:
        teardown_realtime(session)
        if rec is not None:
            rec.close()
            print(f"recorder: ok={rec.ok} rows written {rec.stats.rows_written}, "
                  f"max queue {rec.stats.max_queue}")
        tmp.cleanup()
    steal = _steal_ms() - steal0
    lat = sorted(trace)

    def pct(q: float) -> float:
        return lat[min(n - 1, int(q / 100 * n))] / 1e3

    print(f"--- {'SCHED_FIFO+affinity+mlockall' if fifo else 'normal scheduler'}: "
          f"{n} cycles, busy {busy_us} us, recorder {recorder}; applied {session.applied}; "
          f"warnings {session.warnings}")
    print(f"lateness us: p50 {pct(50):.1f}  p99 {pct(99):.1f}  p99.9 {pct(99.9):.1f}  "
          f"max {lat[-1] / 1e3:.1f}")
    print("histogram:", dict(zip(LATENESS_LABELS, snap.lateness_hist, strict=True)))
    print(f">100us late: {snap.late_gt_100us} ({100 * snap.late_gt_100us / n:.3f} %)  "
          f">1ms late: {snap.late_gt_1ms}  overruns: {snap.overruns}")
    print(f"step cost us: p50 {snap.step_p50_us:.1f} p99 {snap.step_p99_us:.1f} "
          f"max {snap.step_max_us:.1f}; drift at end {snap.drift_ms:.3f} ms")
    print(f"hypervisor steal during the run: {steal:.0f} ms (both vCPUs); load {os.getloadavg()}")
    return {"cycles": n, "busy_us": busy_us, "fifo": fifo, "lateness_p50_us": pct(50),
            "lateness_p99_us": pct(99), "lateness_p99.9_us": pct(99.9),
            "lateness_max_us": lat[-1] / 1e3, "late_gt_100us": snap.late_gt_100us,
            "late_gt_100us_share": snap.late_gt_100us / n, "late_gt_1ms": snap.late_gt_1ms,
            "overruns": snap.overruns, "step_max_us": snap.step_max_us,
            "hypervisor_steal_ms": steal}


def measure_gc() -> None:
    import asammdf  # noqa: F401  - the worker's stack, imported only to weigh the GC
    import can  # noqa: F401
    import cantools  # noqa: F401
    import numpy  # noqa: F401
    import pydantic  # noqa: F401
    import zenoh  # noqa: F401

    gc.unfreeze()
    gc.collect()
    t = time.perf_counter()
    gc.collect()
    before = time.perf_counter() - t
    n_objects = len(gc.get_objects())
    gc.freeze()
    t = time.perf_counter()
    gc.collect()
    after = time.perf_counter() - t
    gc.unfreeze()
    print(f"gc.collect() with the stack imported ({n_objects} tracked objects): "
          f"{before * 1e3:.1f} ms before freeze, {after * 1e3:.2f} ms after freeze")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--busy-us", type=float, default=0.0)
    ap.add_argument("--gc", action="store_true")
    ap.add_argument("--recorder", action="store_true")
    ap.add_argument("--switch-interval", type=float, default=RealtimeConfig().switch_interval_s)
    ap.add_argument("--only", choices=("normal", "fifo"), default=None)
    ap.add_argument("--json", type=Path, default=None,
                    help="also write the figures of the last run to this JSON file")
    a = ap.parse_args()
    figures: dict[str, float] = {}
    print(f"load average: {os.getloadavg()}")
    if a.only != "fifo":
        figures = run_once(a.seconds, a.busy_us, fifo=False, recorder=a.recorder,
                           switch_interval_s=a.switch_interval)
    if a.only != "normal":
        figures = run_once(a.seconds, a.busy_us, fifo=True, recorder=a.recorder,
                           switch_interval_s=a.switch_interval)
    if a.json is not None:
        a.json.write_text(json.dumps(figures, indent=2))
    if a.gc:
        measure_gc()


if __name__ == "__main__":
    main()
