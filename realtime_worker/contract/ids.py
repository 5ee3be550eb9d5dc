"""Bench names and run ids: the one definition of each (no I/O).

Both end up in zenoh key segments, folder names and URLs, so each has a small alphabet:
- a bench name matches ``[a-z0-9_-]{1,32}`` (the bench file's ``bench``, the key chunk);
- a run id matches ``[A-Za-z0-9][A-Za-z0-9_.-]{0,127}``; the backend or the worker makes one
  with :func:`new_run_id`: ``<bench>-<UTC start, yyyymmddTHHMMSS>-<6 hex digits>``;
- a boot id (one per worker transport: its liveliness token's last key chunk, stamped on its
  status, events and telemetry) matches ``[0-9a-f]{16}``; :func:`new_boot_id` makes one.
"""

from __future__ import annotations

import re
import secrets
import time
from typing import Final

from ._codec import ContractError

BENCH_RE: Final = re.compile(r"[a-z0-9_-]{1,32}")
RUN_ID_RE: Final = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}")
BOOT_RE: Final = re.compile(r"[0-9a-f]{16}")


def validate_bench(bench: str) -> str:
    if not isinstance(bench, str) or BENCH_RE.fullmatch(bench) is None:
        raise ContractError(f"bench name {bench!r} must match {BENCH_RE.pattern}")
    return bench


def validate_run_id(run_id: str) -> str:
    if not isinstance(run_id, str) or RUN_ID_RE.fullmatch(run_id) is None:
        raise ContractError(f"run id {run_id!r} must match {RUN_ID_RE.pattern}")
    return run_id


def validate_boot(boot: str) -> str:
    if not isinstance(boot, str) or BOOT_RE.fullmatch(boot) is None:
        raise ContractError(f"boot id {boot!r} must match {BOOT_RE.pattern}")
    return boot


def new_boot_id() -> str:
    """A fresh boot id: 64 random bits, so two worker starts never share one."""
    return secrets.token_hex(8)


def new_run_id(bench: str, now_s: float | None = None) -> str:
    """A fresh run id for ``bench``, sortable by its start time (``now_s``: UTC epoch s)."""
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(now_s))
    return f"{validate_bench(bench)}-{stamp}-{secrets.token_hex(3)}"
