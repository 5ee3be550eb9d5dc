"""What the backend needs from the zenoh side, as a Protocol.

Boundary: no zenoh import here. `backend/zenoh_link.py` (the only module that imports zenoh)
implements this; the app takes any `BenchLink` as a dependency, so tests can hand in the real
link against a worker double.

RPC replies follow the contract (`realtime_worker.contract.RpcReply`, read via `as_dict`):
`{"ok": True, "result": ...}` or `{"ok": False, "error": {"code": str, "message": str}}`; a
timeout is an explicit error reply.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Protocol

Payload = Mapping[str, Any]
StatusCallback = Callable[[str, Any], None]
LivelinessCallback = Callable[[str, bool], None]


class BenchLink(Protocol):
    def start(self) -> None: ...

    def stop(self) -> None: ...

    def on_status(self, cb: Callable[..., None]) -> None: ...

    def on_telemetry(self, cb: Callable[..., None]) -> None: ...

    def on_event(self, cb: Callable[..., None]) -> None: ...

    def on_liveliness(self, cb: LivelinessCallback) -> None: ...

    def get_schema(self, bench: str, timeout_s: float) -> Any: ...

    def get_manifest(self, bench: str, run_id: str, timeout_s: float) -> Any: ...

    def get_chunk(self, bench: str, run_id: str, name: str, offset: int, length: int,
                  timeout_s: float) -> Any: ...

    def call(
        self, bench: str, method: str, payload: Mapping[str, Any] | None = None,
        timeout_s: float = 2.0, caller: str | None = None,
    ) -> Any: ...

    def benches(self) -> Mapping[str, Any]: ...

    @property
    def stats(self) -> Any: ...  # counters with ``untrusted`` and ``replayed`` (messages dropped)


def as_dict(obj: Any) -> dict[str, Any]:
    """Contract payloads may be dataclasses, pydantic models or plain dicts: read them alike."""
    if obj is None:
        return {}
    if isinstance(obj, Mapping):
        return dict(obj)
    dump = getattr(obj, "model_dump", None)
    if callable(dump):
        result = dump()
        assert isinstance(result, dict)
        return result
    to_dict = getattr(obj, "to_dict", None)
    if callable(to_dict):
        result = to_dict()
        assert isinstance(result, dict)
        return result
    slots = getattr(type(obj), "__slots__", None)
    if slots:
        return {name: getattr(obj, name) for name in slots if hasattr(obj, name)}
    if hasattr(obj, "__dict__"):
        return dict(vars(obj))
    raise TypeError(f"cannot read payload of type {type(obj).__name__}")
