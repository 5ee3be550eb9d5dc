"""A real worker process with a backend ZenohLink (``tests.worker.conftest.Rig``) for the
worker's security tests, with bench YAML sections changed per test."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tests.worker.conftest import BENCH, Rig, wait_until

# A loaded shared machine (2 cores, many test processes) has taken over 30 s to import and
# start a worker; the worker's own behaviour is what these tests look at, not its start time.
START_TIMEOUT_S = 120.0


@contextmanager
def running_rig(tmp: Path, **cfg_changes: Any) -> Iterator[Rig]:
    """Started worker + link; ``cfg_changes`` replace top-level bench YAML sections."""
    tmp.mkdir(parents=True, exist_ok=True)
    r = Rig(tmp, **cfg_changes)
    try:
        r.worker.start()
        try:
            wait_until(lambda: (b := r.link.benches().get(BENCH)) is not None and b.alive,
                       START_TIMEOUT_S, "worker liveliness")
            wait_until(lambda: r.col.last_status() is not None, 30.0, "first status")
        except AssertionError:
            raise AssertionError("worker did not come up:\n" + r.worker.log_text()) from None
        yield r
    finally:
        r.close()
