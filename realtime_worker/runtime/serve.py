"""``python -m realtime_worker serve --config configs/benches/virtual.yaml``: the worker process.

Boundary: command line, logging set-up, signals and process lifetime only; everything else is
``realtime_worker.runtime.worker.Worker``. SIGTERM and SIGINT end the process cleanly: an active run
is safe-stopped (aborted with the reason), its recording finalised, then zenoh is closed.
``--max-s`` bounds the process lifetime (tests, demos): reaching it is a clean shutdown too.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from realtime_worker import model_build
from realtime_worker.io.zenoh_config import require_authenticated
from realtime_worker.runtime.bench_config import BenchConfigError, load_bench_config

log = logging.getLogger(__name__)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "serve", help="run the real-time worker of one bench (zenoh, CAN, 1 kHz loop)")
    p.add_argument("--config", required=True, help="bench YAML, e.g. configs/benches/virtual.yaml")
    p.add_argument("--data-dir", default=None, help="override data_dir (runs in DATA/runs/)")
    p.add_argument("--zenoh-connect", action="append", default=None,
                   help="zenoh connect endpoint (repeatable), e.g. tcp/127.0.0.1:7447")
    p.add_argument("--zenoh-listen", action="append", default=None,
                   help="zenoh listen endpoint (repeatable, explicit address)")
    p.add_argument("--zenoh-mode", choices=("peer", "client"), default=None,
                   help="zenoh mode: peer (default) or client of a site router")
    p.add_argument("--zenoh-identity", default=None,
                   help="this worker's zenoh credentials folder (credentials init/certs)")
    p.add_argument("--zenoh-insecure-loopback", action="store_true", default=None,
                   help="serve without zenoh credentials (every endpoint on loopback)")
    p.add_argument("--max-s", type=float, default=None,
                   help="shut down cleanly after this many seconds")
    p.add_argument("--log-level", default="INFO")
    p.set_defaults(func=main)
    return p


def main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level.upper(),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    overrides: dict[str, Any] = {}
    if args.data_dir is not None:
        overrides["data_dir"] = args.data_dir
    try:
        cfg = load_bench_config(Path(args.config), **overrides)
        flags = {"connect": args.zenoh_connect and tuple(args.zenoh_connect),
                 "listen": args.zenoh_listen and tuple(args.zenoh_listen),
                 "mode": args.zenoh_mode, "identity": args.zenoh_identity,
                 "insecure_loopback": args.zenoh_insecure_loopback}
        if any(v is not None for v in flags.values()):
            z = {**cfg.zenoh.model_dump(), **{k: v for k, v in flags.items() if v is not None}}
            # validated as a whole, with a clear error naming the setting
            cfg = cfg.model_copy(update={"zenoh": type(cfg.zenoh).model_validate(z)})
        require_authenticated(cfg.zenoh.settings(), cfg.zenoh.insecure_loopback,
                              f"worker {cfg.bench}")
    except (BenchConfigError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from realtime_worker.runtime.worker import Worker  # heavy imports after argument checks

    worker = Worker(cfg)
    stop = threading.Event()

    def on_signal(signum: int, _frame: Any) -> None:
        worker.request_shutdown(signal.Signals(signum).name)
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        worker.start()
    except Exception as exc:  # noqa: BLE001 - a busy port or a missing CAN adapter
        log.error("worker %s could not start: %s", cfg.bench, exc)
        worker.request_shutdown("start failed")
        worker.join(1.0)  # releases the CAN bus and zenoh session opened so far
        return 1
    log.info("worker %s serving (zenoh connect %s, listen %s, data %s; %s model)", cfg.bench,
             list(cfg.zenoh.connect), list(cfg.zenoh.listen), cfg.data_dir, model_build())
    print("READY", flush=True)
    deadline = time.monotonic() + args.max_s if args.max_s is not None else None
    died = False
    while not stop.wait(0.2):
        if deadline is not None and time.monotonic() > deadline:
            worker.request_shutdown("max-s reached")
            break
        if not worker.alive():  # never by a request (each is refused or answered internal)
            died = True
            log.error("worker %s: control thread ended unexpectedly", cfg.bench)
            break
    ok = worker.join(30.0)
    log.info("worker %s stopped%s", cfg.bench, "" if ok else " (control thread stuck)")
    return 0 if ok and not died else 1
