"""Drive cycles: the built-in traces (`cycles/*.csv` + `cycles/cycle_stats.json`) and uploads.

Boundary: file access under two folders only (built-ins read-only, uploads in
`data/cycles/`). Uploads are validated by the model's loader
(`realtime_worker.io.cycle_files.load_cycle_csv`, raising `CycleFileError` with (line, message)
pairs); without that module a strict interim check with the same error shape is used.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from realtime_worker.contract.units import KMH_PER_MPS


class CycleInvalid(ValueError):
    def __init__(self, errors: list[tuple[int, str]]) -> None:
        super().__init__("; ".join(f"line {line}: {msg}" for line, msg in errors))
        self.errors = errors


@dataclass(frozen=True, slots=True)
class CycleInfo:
    name: str
    source: str  # "builtin" | "upload"
    owner: str | None
    stats: dict[str, Any]


def _interim_validate(text: str) -> tuple[list[float], list[float]]:
    """time_s,speed_kmh CSV: header, numeric, time strictly increasing, speed >= 0."""
    errors: list[tuple[int, str]] = []
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        raise CycleInvalid([(1, "empty file")])
    header = [h.strip() for h in rows[0]]
    if header[:2] != ["time_s", "speed_kmh"]:
        raise CycleInvalid([(1, f"header must be 'time_s,speed_kmh', got {','.join(header)!r}")])
    times: list[float] = []
    speeds_kmh: list[float] = []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) < 2:
            errors.append((lineno, f"expected 2 columns, got {len(row)}"))
            continue
        try:
            t, v = float(row[0]), float(row[1])
        except ValueError:
            errors.append((lineno, f"not a number: {row[0]!r}, {row[1]!r}"))
            continue
        if not (math.isfinite(t) and math.isfinite(v)):
            errors.append((lineno, "non-finite value"))
        elif v < 0:
            errors.append((lineno, f"negative speed {v}"))
        elif times and t <= times[-1]:
            errors.append((lineno, f"time {t} not after {times[-1]}"))
        else:
            times.append(t)
            speeds_kmh.append(v)
        if len(errors) >= 20:
            break
    if not errors and len(times) < 2:
        errors.append((len(rows), "need at least 2 samples"))
    if errors:
        raise CycleInvalid(errors)
    return times, speeds_kmh


def _validate(text: str) -> dict[str, Any]:
    """Run the model's loader on the text; return its statistics."""
    try:
        from realtime_worker.io.cycle_files import CycleFileError, cycle_stats, load_cycle_csv
    except ImportError:  # the worker package without the cycle loader: strict interim check
        times, speeds = _interim_validate(text)
        return _stats(times, speeds)
    if "\n" not in text:
        text += "\n"  # the loader takes text only when it has a newline (else: a path)
    try:
        cycle = load_cycle_csv(text)
    except CycleFileError as exc:
        raise CycleInvalid([(int(line), str(msg)) for line, msg in exc.errors]) from exc
    stats: dict[str, Any] = dict(cycle_stats(cycle))
    stats["n_samples"] = len(cycle.time_s)
    return stats


def _stats(times: list[float], speeds_kmh: list[float]) -> dict[str, Any]:
    distance_m = sum((t1 - t0) * (v0 + v1) / 2 / KMH_PER_MPS for t0, t1, v0, v1 in
                     zip(times, times[1:], speeds_kmh, speeds_kmh[1:], strict=False))
    return {"n_samples": len(times), "duration_s": times[-1] - times[0],
            "distance_km": distance_m / 1000.0, "v_max_kmh": max(speeds_kmh),
            "v_mean_kmh": (distance_m / 1000.0) / ((times[-1] - times[0]) / 3600.0)}


class CycleStore:
    def __init__(self, builtin_dir: Path, uploads_dir: Path) -> None:
        self.builtin_dir = builtin_dir
        self.uploads_dir = uploads_dir

    def builtin(self) -> list[CycleInfo]:
        stats_path = self.builtin_dir / "cycle_stats.json"
        stats: dict[str, Any] = {}
        if stats_path.is_file():
            stats = json.loads(stats_path.read_text())
        out = []
        for path in sorted(self.builtin_dir.glob("*.csv")):
            entry = stats.get(path.stem, {})
            out.append(CycleInfo(path.stem, "builtin", None, dict(entry.get("stats", {}))))
        return out

    def is_builtin(self, name: str) -> bool:
        return (self.builtin_dir / f"{name}.csv").is_file()

    def validate(self, text: str) -> dict[str, Any]:
        return _validate(text)

    def save_upload(self, name: str, text: str) -> Path:
        self.uploads_dir.mkdir(parents=True, exist_ok=True)
        path = self.uploads_dir / f"{name}.csv"
        tmp = path.with_suffix(".csv.part")
        tmp.write_text(text)
        tmp.replace(path)
        return path

    def upload_path(self, name: str) -> Path:
        return self.uploads_dir / f"{name}.csv"

    def trace(self, path: Path, points: int) -> tuple[list[float], list[float]]:
        """A stored cycle's (time_s, speed_kmh) reduced to about `points` samples for a small
        plot: the peak of each bucket, so short peaks stay visible."""
        times: list[float] = []
        speeds: list[float] = []
        with path.open(newline="") as fh:
            for row in csv.reader(fh):
                try:
                    t, v = float(row[0]), float(row[1])
                except (ValueError, IndexError):
                    continue  # header or blank line (stored files were validated)
                times.append(t)
                speeds.append(v)
        step = max(1, math.ceil(len(times) / max(points, 2)))
        out_t = [times[i] for i in range(0, len(times), step)]
        out_v = [max(speeds[i:i + step]) for i in range(0, len(speeds), step)]
        return out_t, out_v
