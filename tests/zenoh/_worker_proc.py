"""A worker-side process for the zenoh tests: WorkerTransport + CommandMailbox + a fake loop.

Usage: python -m tests.zenoh._worker_proc BENCH BACKEND_PORT LISTEN_PORT
Prints READY when declared, then runs a 1 ms fake loop (status at 10 Hz, telemetry every step)
until stdin closes or 60 s pass, so it always stops by itself.
"""

from __future__ import annotations

import sys
import threading
import time

from realtime_worker import contract as c
from realtime_worker.runtime.transport import CommandMailbox, WorkerTransport
from tests.zenoh.conftest import SCHEMA, worker_settings


def main() -> None:
    bench, backend_port, listen_port = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    done = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
    box = CommandMailbox(ack_timeout_s=0.5)
    state = c.RunState.IDLE
    with WorkerTransport(bench, worker_settings(backend_port, listen_port), box, SCHEMA) as w:
        print("READY", flush=True)
        t_end = time.monotonic() + 60.0
        step = 0
        while not done.is_set() and time.monotonic() < t_end:
            cmd = box.poll()
            if cmd is not None:
                if cmd.request.method is c.RpcMethod.GET_PARAMS:
                    cmd.complete(c.reply_ok({p.name: p.value for p in SCHEMA.parameters}))
                elif cmd.request.method is c.RpcMethod.START and state is c.RunState.IDLE:
                    state = c.RunState.RUNNING
                    w.offer_event(c.Event(step * 1e-3, time.time(), c.EventKind.TRANSITION,
                                          c.Severity.INFO, "idle -> running"))
                    cmd.complete(c.reply_ok({"state": state.value}))
                else:
                    cmd.complete(c.reply_error(
                        c.ErrorCode.REFUSED, f"{cmd.request.method.value} refused in {state}"))
            w.offer_telemetry(step * 1e-3, [step * 0.01, 0.6, 50.0])
            if step % 100 == 0:
                w.offer_status(c.Status(state, t_s=step * 1e-3))
            step += 1
            time.sleep(0.001)


if __name__ == "__main__":
    main()
