"""Backend memory under a burst of logins: 40 concurrent correct logins (argon2id, 64 MiB per
hash) with the hashing bound as configured (2 at once) and, for comparison, with 40 slots
(what the backend did before it bounded them).

Real parts: `python -m backend` (uvicorn on a random loopback port, SQLite), httpx clients in
threads. The figure is the backend process's peak RSS (VmHWM) after the burst, and how long
the burst took.
Run: PYTHONPATH=. python benchmarks/backend_login_memory.py [--logins 40]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx

from backend.launcher import settings_env
from tests.backend.conftest import REPO, make_settings
from tests.helpers import free_port, wait_for

PASSWORD = "bench-pass-1"


def _hwm_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        return next(int(ln.split()[1]) for ln in f if ln.startswith("VmHWM:")) / 1024


def burst(tmp: Path, slots: int, logins: int) -> tuple[float, float, float, dict[int, int]]:
    settings = make_settings(tmp, free_port(), port=free_port(), login_hash_concurrency=slots,
                             login_hash_wait_s=60.0)
    env = {**os.environ, **settings_env(settings), "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "backend"], env=env, cwd=tmp,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    assert proc.stdout is not None
    out = proc.stdout
    threading.Thread(target=lambda: lines.extend(iter(out.readline, "")), daemon=True).start()
    try:
        url = wait_for(lambda: next((ln.strip() for ln in lines if "token=" in ln), None),
                       180.0, "login URL")
        base = f"http://127.0.0.1:{settings.port}"
        with httpx.Client(base_url=base, timeout=120) as c:
            wait_for(lambda: c.get("/api/health").status_code == 200, 60.0, "backend up")
            token = c.get("/api/auth/token", params={"token": url.split("token=", 1)[1]}
                          ).json()["token"]
            c.cookies.clear()
            c.post("/api/auth/users", headers={"Authorization": f"Bearer {token}"},
                   json={"username": "vera", "password": PASSWORD, "role": "viewer"})
        time.sleep(1.0)
        before = _hwm_mb(proc.pid)

        def login(_: int) -> int:
            with httpx.Client(base_url=base, timeout=120) as c:
                return c.post("/api/auth/login",
                              json={"username": "vera", "password": PASSWORD}).status_code

        t0 = time.perf_counter()
        with ThreadPoolExecutor(logins) as pool:
            codes = list(pool.map(login, range(logins)))
        took = time.perf_counter() - t0
        return before, _hwm_mb(proc.pid), took, {c: codes.count(c) for c in set(codes)}
    finally:
        proc.terminate()
        proc.wait(timeout=15)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--logins", type=int, default=40)
    args = ap.parse_args()
    for slots in (2, args.logins):
        with tempfile.TemporaryDirectory(prefix="hevbench-login-") as tmp:
            before, peak, took, codes = burst(Path(tmp), slots, args.logins)
        print(f"{args.logins} concurrent logins, {slots:2d} hashing slots: backend peak RSS "
              f"{before:.0f} -> {peak:.0f} MB, burst {took:.1f} s, answers {codes}")


if __name__ == "__main__":
    main()
