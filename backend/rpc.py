"""Calling a worker's rpc and turning its reply into a result or a clear HTTP error.

Boundary: translation only. The worker owns the rules; its refusal reaches the caller with
its code and message.
"""

from __future__ import annotations

from typing import Any

from fastapi import HTTPException, status

from backend.deps import Services
from backend.link import as_dict
from backend.locks import BenchLock

_CODE_TO_HTTP = {
    "timeout": status.HTTP_504_GATEWAY_TIMEOUT,
    "internal": status.HTTP_502_BAD_GATEWAY,
    "unavailable": status.HTTP_503_SERVICE_UNAVAILABLE,
    "no_worker": status.HTTP_503_SERVICE_UNAVAILABLE,
    "bad_request": status.HTTP_422_UNPROCESSABLE_CONTENT,
    "invalid": status.HTTP_422_UNPROCESSABLE_CONTENT,
    "unknown_method": status.HTTP_422_UNPROCESSABLE_CONTENT,
}


def http_status_of(code: str) -> int:
    """The HTTP status of a worker error code: a request problem is 422, no answer 504/503,
    anything else (``refused``: the run state or a device forbids it) a conflict, 409."""
    return _CODE_TO_HTTP.get(code, status.HTTP_409_CONFLICT)


def error_of(raw_reply: Any) -> tuple[str, str] | None:
    reply = as_dict(raw_reply)
    if reply.get("ok") is True:
        return None
    error = reply.get("error") or {}
    return str(error.get("code", "error")), str(error.get("message", "worker refused"))


def call(svc: Services, bench: str, method: str, payload: dict[str, Any],
         caller: str | None = None, extra_s: float = 0.0) -> Any:
    """The worker's result, or an HTTPException; waits ``rpc_timeout_s`` (+ ``extra_s``)."""
    reply = as_dict(svc.link.call(bench, method, payload, svc.settings.rpc_timeout_s + extra_s,
                                  caller=caller))
    err = error_of(reply)
    if err is not None:
        code, message = err
        raise HTTPException(http_status_of(code),
                            {"code": code, "message": message, "bench": bench,
                             "method": method})
    return reply.get("result")


def require_bench(svc: Services, bench: str) -> None:
    view = svc.fleet.view(bench)
    if view is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"unknown bench {bench!r}")
    if not view.alive:
        raise HTTPException(status.HTTP_409_CONFLICT, f"bench {bench!r} is offline")


def locked(bench: str, lock: BenchLock) -> HTTPException:
    """409 naming the lock's owner, since when (and until when, if it expires)."""
    return HTTPException(status.HTTP_409_CONFLICT,
                         f"bench {bench!r} is locked by {lock.describe()}")


def require_lock(svc: Services, bench: str, username: str) -> None:
    lock = svc.fleet.lock_of(bench)
    if lock is not None and lock.owner != username:
        raise locked(bench, lock)
