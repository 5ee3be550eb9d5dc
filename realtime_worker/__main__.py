"""Command line: ``python -m realtime_worker simulate ...`` (offline) and ``serve`` (real time)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from realtime_worker.io.cycle_files import CycleFileError
from realtime_worker.io.map_files import MapFileError
from realtime_worker.io.vehicle_files import VehicleConfigError, vehicle_path
from realtime_worker.model.cycles import CycleError
from realtime_worker.runtime.serve import add_parser as add_serve_parser


def _vehicle_arg(v: str | None) -> Path | None:
    """A vehicle YAML path, or a name from configs/vehicles/ (as the console and API use)."""
    if v is None or Path(v).is_file():
        return None if v is None else Path(v)
    try:
        return vehicle_path(v)
    except ValueError as exc:
        raise ValueError(f"vehicle {v!r} is no file, and as a name: {exc}") from None


def _simulate(args: argparse.Namespace) -> int:
    from realtime_worker.offline.simulate import format_summary, simulate

    summary = simulate(
        _vehicle_arg(args.vehicle),
        args.cycle,
        Path(args.out),
        dt_s=args.dt,
        soc_init=args.soc_init,
        compare=not args.no_compare,
        plots=not args.no_plots,
        progress=not args.quiet,
        output_rate_hz=args.output_rate_hz,
        ice_model=args.ice,
        fmu=args.fmu,
        fmu_mapping=args.fmu_mapping,
        start_temp_c=args.start_temp_c,
        hot=True if args.hot else None,
    )
    print(format_summary(summary))
    print(f"results in {args.out}/ (summary.json, timeseries.parquet, *.png)")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m realtime_worker")
    sub = ap.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="simulate a drive cycle offline, as fast as possible")
    sim.add_argument("--vehicle", default=None,
                     help="vehicle YAML path or a name from configs/vehicles/ "
                          "(default: golf_gte_p2)")
    sim.add_argument("--cycle", required=True, help="built-in cycle name or a CSV path")
    sim.add_argument("--dt", type=float, default=0.001, help="step in s (default 0.001)")
    sim.add_argument("--out", required=True, help="output folder")
    sim.add_argument("--soc-init", type=float, default=None, help="override the initial SOC")
    sim.add_argument("--no-compare", action="store_true", help="skip the conventional twin")
    sim.add_argument("--no-plots", action="store_true")
    sim.add_argument("--quiet", action="store_true", help="no progress bar")
    sim.add_argument("--output-rate-hz", type=float, default=100.0,
                     help="timeseries.parquet sample rate (default 100 Hz)")
    sim.add_argument("--ice", choices=("map", "thermal", "fmu"), default=None,
                     help="ICE model (default: the vehicle's ice.model, map)")
    sim.add_argument("--fmu", default=None, help="FMU file for --ice fmu")
    sim.add_argument("--fmu-mapping", default=None, help="variable-mapping YAML for --ice fmu")
    start = sim.add_mutually_exclusive_group()
    start.add_argument("--start-temp-c", type=float, default=None,
                       help="cold start: soak temperature in degC (default: ambient, 23)")
    start.add_argument("--hot", action="store_true", help="hot start (warmed-up engine)")
    sim.set_defaults(func=_simulate)
    add_serve_parser(sub)
    args = ap.parse_args(argv)
    try:
        return int(args.func(args))
    except (VehicleConfigError, CycleFileError, CycleError, MapFileError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
