"""Child process for the SIGKILL test: records a ramp at 1 kHz until killed.

argv: run_dir progress_file. Writes the number of rows pushed into an 8-byte mmap'd
progress file every step so the parent knows how many rows existed at the kill.
"""

from __future__ import annotations

import mmap
import struct
import sys
from dataclasses import dataclass
from pathlib import Path

from realtime_worker.contract import Pace
from realtime_worker.runtime.loop import Loop, LoopConfig, RealtimeConfig
from realtime_worker.runtime.recorder import Recorder


@dataclass(frozen=True)
class Ch:
    name: str
    unit: str


def main() -> None:
    run_dir, progress = Path(sys.argv[1]), Path(sys.argv[2])
    progress.write_bytes(b"\0" * 8)
    with open(progress, "r+b") as pf:
        mm = mmap.mmap(pf.fileno(), 8)
        chans = [Ch("t_s", "s")] + [Ch(f"ch{i}", "N.m") for i in range(59)]
        rec = Recorder(run_dir, chans, dt_s=0.001, metadata={"run_id": run_dir.name})
        rec.start()
        pack = struct.Struct("<q").pack_into
        base = tuple(float(i) for i in range(59))

        def step(k: int, t_s: float, period_s: float) -> None:
            rec.push((t_s, *base))
            pack(mm, 0, k + 1)
            if k % 500 == 0:
                rec.push_event(t_s, "mode", f"tick {k}")

        cfg = LoopConfig(mode=Pace.REALTIME, realtime=RealtimeConfig(sched_fifo=False))
        Loop(step, cfg).run(max_steps=600_000)  # the parent kills us long before


if __name__ == "__main__":
    main()
