"""What a run request names, resolved: the vehicle (cached) and the cycle argument.

Boundary: reads files through ``io`` only; the worker resolves its start requests with it
(``python -m realtime_worker simulate`` takes a vehicle file and a cycle name or CSV as they
are). Errors are the io layer's (``VehicleConfigError``, ``CycleError``, ``MapFileError``,
``OSError``), naming the problem.

A worker's start request (``start_cycle``) names a library cycle in its RunSpec (with an
optional ``@start:end`` slice) or carries an uploaded cycle as CSV text; it never names a path.
"""

from __future__ import annotations

from pathlib import Path

from realtime_worker import contract as c
from realtime_worker.io.cycle_files import builtin_cycles, load_cycle, load_cycle_csv, slice_cycle
from realtime_worker.io.map_files import MapFileError
from realtime_worker.io.vehicle_files import VEHICLES_DIR, VehicleConfigError, load_vehicle
from realtime_worker.model.cycles import Cycle, CycleError
from realtime_worker.model.params import VehicleParams


class BadStartRequest(ValueError):
    """A start request whose content is wrong (e.g. the uploaded cycle's CSV): the caller's
    error (``bad_request``), not a refusal of the worker's state."""


def start_cycle(args: c.StartArgs) -> Cycle:
    """The cycle of a start request: uploaded content, or a library name; either sliced as
    the spec says."""
    spec = args.spec
    name = spec.cycle_name
    if args.cycle_csv is not None:
        try:
            text = args.cycle_csv if "\n" in args.cycle_csv else args.cycle_csv + "\n"
            base = load_cycle_csv(text, name=name)  # text with a newline: never a path
        except CycleError as exc:
            raise BadStartRequest(f"uploaded cycle {name!r}: "
                                  f"{str(exc).replace('<text>', 'CSV')}") from None
    elif name not in builtin_cycles():
        raise BadStartRequest(f"unknown cycle {name!r}: not a built-in name "
                              f"({', '.join(builtin_cycles())}); an uploaded cycle travels "
                              "as its CSV text (cycle_csv)")
    else:
        base = load_cycle(name)
    try:
        return slice_cycle(base, spec.cycle_slice)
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
