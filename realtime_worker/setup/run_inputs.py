"""What a run request names, resolved: the vehicle (cached) and the cycle argument.

Boundary: reads files through ``io`` only; the worker resolves its start requests with it
(``python -m realtime_worker simulate`` takes a vehicle file and a cycle name or CSV as they
are). Errors are the io layer's (``VehicleConfigError``, ``CycleError``, ``MapFileError``,
``OSError``), naming the problem.

Cycle argument (offline CLI): a built-in name (``nedc``), an absolute CSV path, or either with
a slice suffix ``@start:end`` in seconds (``wltc_class3b@0:120``): the trace between the two
times, shifted to start at 0. A worker's start request (``start_cycle``) names a built-in cycle
(with a slice) or carries an uploaded cycle as CSV text; it never names a path.
"""

from __future__ import annotations

import re
from pathlib import Path

from realtime_worker import contract as c
from realtime_worker.io.cycle_files import builtin_cycles, load_cycle, load_cycle_csv
from realtime_worker.io.map_files import MapFileError
from realtime_worker.io.vehicle_files import VEHICLES_DIR, VehicleConfigError, load_vehicle
from realtime_worker.model.cycles import Cycle, CycleError
from realtime_worker.model.params import VehicleParams

_SLICE_RE = re.compile(r"^(?P<name>.+)@(?P<a>\d+(\.\d+)?):(?P<b>\d+(\.\d+)?)$")


def resolve_cycle(arg: str) -> Cycle:
    m = _SLICE_RE.match(arg)
    if m is None:
        return load_cycle(arg)
    base = load_cycle(m["name"])
    a, b = float(m["a"]), float(m["b"])
    t0, t1 = base.time_s[0], base.time_s[-1]
    if not t0 <= a < b <= t1:
        raise CycleError(f"cycle slice {arg!r}: need {t0:g} <= start < end <= {t1:g} s")
    ts = [a] + [t for t in base.time_s if a < t < b] + [b]
    grade = None if base.grade_rad is None else [base.grade_at(t) for t in ts]
    return Cycle(f"{base.name}@{a:g}:{b:g}", [t - a for t in ts],
                 [base.speed_at(t) for t in ts], grade)


class BadStartRequest(ValueError):
    """A start request whose content is wrong (e.g. the uploaded cycle's CSV): the caller's
    error (``bad_request``), not a refusal of the worker's state."""


def start_cycle(args: c.StartArgs) -> Cycle:
    """The cycle of a start request: uploaded content, or a built-in name (with a slice)."""
    if args.cycle_csv is not None:
        try:
            text = args.cycle_csv if "\n" in args.cycle_csv else args.cycle_csv + "\n"
            return load_cycle_csv(text, name=args.cycle)  # text with a newline: never a path
        except CycleError as exc:
            raise BadStartRequest(f"uploaded cycle {args.cycle!r}: "
                                  f"{str(exc).replace('<text>', 'CSV')}") from None
    m = _SLICE_RE.match(args.cycle)
    if (m["name"] if m else args.cycle) not in builtin_cycles():
        raise BadStartRequest(f"unknown cycle {args.cycle!r}: not a built-in name "
                              f"({', '.join(builtin_cycles())}); an uploaded cycle travels "
                              "as its CSV text (cycle_csv)")
    try:
        return resolve_cycle(args.cycle)
    except CycleError as exc:  # a slice outside the cycle
        raise BadStartRequest(str(exc)) from None


_VEHICLES: dict[Path, tuple[float, VehicleParams]] = {}


def cached_vehicle(path: Path) -> VehicleParams:
    """Vehicles are read once (0.3-0.7 s each with their maps) and again only when the file
    changed, so a start request is answered well within the backend's rpc timeout."""
    mtime = path.stat().st_mtime
    hit = _VEHICLES.get(path)
    if hit is not None and hit[0] == mtime:
        return hit[1]
    vp = load_vehicle(path)
    _VEHICLES[path] = (mtime, vp)
    return vp


def preload_vehicles() -> list[str]:
    """Load every configs/vehicles/*.yaml at worker start; returns the problems found."""
    problems = []
    for p in sorted(VEHICLES_DIR.glob("*.yaml")):
        try:
            cached_vehicle(p)
        except (VehicleConfigError, MapFileError, OSError) as exc:
            problems.append(f"{p.name}: {exc}")
    return problems
