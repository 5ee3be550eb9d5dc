"""A real worker process with a backend ZenohLink (``tests.worker.conftest.Rig``) for the
worker's security tests, with bench YAML sections changed per test."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from tests.worker.conftest import Rig


@contextmanager
def running_rig(tmp: Path, **cfg_changes: Any) -> Iterator[Rig]:
    """Started worker + link; ``cfg_changes`` replace top-level bench YAML sections."""
    tmp.mkdir(parents=True, exist_ok=True)
    r = Rig(tmp, **cfg_changes)
    try:
        r.start_worker()
        yield r
    finally:
        r.close()
