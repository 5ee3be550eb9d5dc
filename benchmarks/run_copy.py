"""Copying a finished run from a worker to the backend over zenoh: throughput and memory.

Usage:
    PYTHONPATH=. python benchmarks/run_copy.py [--mb 550] [--chunk-kib 1024]

A run folder with a random ``recording.mf4`` of ``--mb`` MB (557 MB: an uncompressed NEDC at
1 kHz; 79 MB with the worker's default compression) is served by the worker's
``ResultsServer`` on a zenoh session of its own, in a child process; the backend's
``RunCopies`` in this process fetches it over loopback (real zenoh, real SQLite). Reported:
wall time and MB/s of the recording's copy (chunks, per-chunk sha256, the whole file's sha256
at the end), the peak RSS growth of both processes during the copy (the target: a few chunks,
never the file), and the time the worker needs for the file's digest (its first manifest).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SERVE = """
import resource, sys, time, zenoh
from realtime_worker import contract as c
from realtime_worker.runtime.results_server import ResultsServer
from realtime_worker.io.zenoh_config import ZenohSettings, build_config
root, port, listen = sys.argv[1], sys.argv[2], sys.argv[3]
server = ResultsServer("copybench", root)
s = zenoh.open(build_config(ZenohSettings(connect=(f"tcp/127.0.0.1:{port}",),
                                          listen=(f"tcp/127.0.0.1:{listen}",))))
q = s.declare_queryable(c.runs_wildcard("copybench"), lambda q: q.reply(
    q.key_expr, server.answer(str(q.key_expr), q.payload.to_bytes() if q.payload else None)))
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print("READY", rss0, flush=True)
sys.stdin.readline()
print("RSS", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, flush=True)
q.undeclare()
s.close()
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mb", type=float, default=550.0)
    ap.add_argument("--chunk-kib", type=int, default=1024)
    a = ap.parse_args()
    from backend.db import Database
    from backend.repos import Repo, Run, RunStatus
    from backend.run_copies import RunCopies
    from backend.zenoh_link import ZenohLink
    from realtime_worker.io.zenoh_config import ZenohSettings
    from tests.helpers import free_port

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "worker" / "runs"
        folder = root / "bench-run"
        folder.mkdir(parents=True)
        (folder / "run.json").write_text(json.dumps({"state": "finished", "reason": "end"}))
        with open(folder / "recording.mf4", "wb") as f:
            left = int(a.mb * 1e6)
            while left > 0:
                f.write(os.urandom(min(left, 1 << 20)))
                left -= 1 << 20
        port = free_port()
        link = ZenohLink(ZenohSettings(listen=(f"tcp/127.0.0.1:{port}",)))
        link.start()
        child = subprocess.Popen([sys.executable, "-c", SERVE, str(root), str(port),
                                  str(free_port())], stdin=subprocess.PIPE,
                                 stdout=subprocess.PIPE, text=True)
        assert child.stdout is not None and child.stdin is not None
        worker_rss0 = int(child.stdout.readline().split()[1])
        repo = Repo(Database(Path(tmp) / "backend.sqlite3"))
        repo.db.migrate()
        repo.add_run(Run("bench-run", "copybench", "nedc", "v", "simulated", "offline",
                         RunStatus.finished, None, None, 0.0, 1.0, None, None))
        copies = RunCopies(link, repo, Path(tmp) / "backend" / "runs",
                           chunk_bytes=a.chunk_kib * 1024, timeout_s=120.0)
        time.sleep(1.0)  # the child's session joins ours
        t0 = time.perf_counter()
        m = link.get_manifest("copybench", "bench-run", 120.0)
        digest_s = time.perf_counter() - t0
        assert not hasattr(m, "code"), m
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        t0 = time.perf_counter()
        copies.fetch("copybench", "bench-run")
        wall = time.perf_counter() - t0
        rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        child.stdin.write("\n")
        child.stdin.flush()
        worker_rss1 = int(child.stdout.readline().split()[1])
        link.stop()
        try:
            child.wait(timeout=30)
        except subprocess.TimeoutExpired:
            child.kill()
        state = json.loads((Path(tmp) / "backend/runs/bench-run/transfer.json").read_text())
        assert state["files"]["recording.mf4"]["state"] == "complete", state
        print(f"recording {a.mb:g} MB, chunks of {a.chunk_kib} KiB over loopback zenoh")
        print(f"  worker digest (first manifest): {digest_s:.2f} s")
        print(f"  copy: {wall:.2f} s, {a.mb / wall:.0f} MB/s (incl. the manifest again and "
              "both sha256)")
        print(f"  peak RSS growth: backend {(rss1 - rss0) / 1024:.0f} MB, worker "
              f"{(worker_rss1 - worker_rss0) / 1024:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
