"""Checks of the worker's storage and of a running run made off the loop.

Boundary: runs on the status thread (about twice a second) and, for a start, on the control
thread before the run is built; it reads the file system and the loop's counters, never
touches the model, the bench or the supervisor. What it finds comes back as data: events to
publish, and at most one ``Trip`` per run, which the control thread turns into a safe stop
between two steps.

Per run: the run folder and its journal still exist (removed during a run: the run is faulted,
the recording is lost, the worker stays up), the recorder's writer has not failed, the free
space on ``data_dir`` (``storage`` in the bench YAML: a warning alarm when low, a safe stop
when nearly gone) and the cycles the loop skipped (``LatenessPolicy.skip_missed``: said as a
warning, since the model time then lags the wall clock).
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

from realtime_worker.contract.units import BYTES_PER_MIB
from realtime_worker.runtime.bench_config import StorageSettings
from realtime_worker.runtime.run_context import RunCtx
from realtime_worker.runtime.supervisor import Command


@dataclass(frozen=True, slots=True)
class Trip:
    """A safe stop the control thread applies: ``command`` (ABORT or FAULT) with ``reason``;
    ``name`` heads its alarm ("<name> shutdown: <reason>")."""

    name: str
    command: Command
    reason: str


@dataclass(slots=True)
class Findings:
    alarms: list[str] = field(default_factory=list)  # warning alarms of the run
    warnings: list[str] = field(default_factory=list)  # warning events of the run
    trip: Trip | None = None


@dataclass(slots=True)
class _Seen:
    run_id: str
    skipped: int = 0
    low_space: bool = False
    tripped: bool = False


def free_mib(path: Path) -> float:
    """Free space (MiB, for unprivileged writers) of the file system holding ``path`` or,
    if it does not exist (yet), its nearest existing parent."""
    p = Path(path).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return shutil.disk_usage(p).free / BYTES_PER_MIB


class RunHealth:
    """``start_problem()`` before a run is built; ``check(run)`` while it runs."""

    def __init__(self, storage: StorageSettings, runs_dir: Path) -> None:
        self.storage = storage
        self.runs_dir = Path(runs_dir)
        self._seen: _Seen | None = None

    def start_problem(self) -> str:
        """'' if there is room for a run, else why a start is refused."""
        need = self.storage.min_free_start_mb
        try:
            free = free_mib(self.runs_dir)
        except OSError as exc:
            return f"free space of {self.runs_dir} unreadable: {exc}"
        if free < need:
            return (f"only {free:.0f} MiB free for {self.runs_dir}, below the "
                    f"{need:g} MiB a run needs to start (storage.min_free_start_mb)")
        return ""

    def check(self, r: RunCtx, dt_s: float) -> Findings:
        """What is wrong with run ``r`` now; a trip is reported once per run."""
        seen = self._seen
        if seen is None or seen.run_id != r.run_id:
            seen = self._seen = _Seen(r.run_id)
        out = Findings()
        loop = r.res.loop
        if loop is not None and loop.stats.skipped != seen.skipped:
            total = loop.stats.skipped
            out.warnings.append(
                f"real-time loop behind: {total - seen.skipped} cycle(s) skipped "
                f"({(total - seen.skipped) * dt_s * 1e3:.0f} ms of wall time without a step, "
                f"no burst of late steps); the model time is now {total * dt_s:.3f} s behind "
                "the wall clock")
            seen.skipped = total
        trip = self._trip(r, out, seen)
        if trip is not None and not seen.tripped:
            seen.tripped = True
            out.trip = trip
        return out

    def _trip(self, r: RunCtx, out: Findings, seen: _Seen) -> Trip | None:
        rec = r.res.recorder
        if not r.info.run_dir.is_dir() or not rec.journal_path.is_file():
            return Trip("run_folder", Command.FAULT,
                        f"run folder {r.info.run_dir} vanished during the run (removed from "
                        "outside the worker): its recording is lost")
        if rec.fault:
            return Trip("recorder", Command.ABORT, rec.fault)
        try:
            free = free_mib(r.info.run_dir)
        except OSError as exc:
            return Trip("storage", Command.ABORT,
                        f"free space of {r.info.run_dir} unreadable: {exc}")
        st = self.storage
        if free < st.min_free_run_mb:
            return Trip("storage", Command.ABORT, f"{free:.0f} MiB free for "
                        f"{r.info.run_dir}, below storage.min_free_run_mb "
                        f"({st.min_free_run_mb:g} MiB); the recording is finalised while "
                        "it still fits")
        low = free < st.low_free_mb
        if low and not seen.low_space:
            out.alarms.append(f"storage low: {free:.0f} MiB free for {r.info.run_dir} "
                                f"(storage.low_free_mb {st.low_free_mb:g} MiB; the run stops "
                                f"below {st.min_free_run_mb:g} MiB)")
        seen.low_space = low
        return None
