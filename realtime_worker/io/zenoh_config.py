"""Build a ``zenoh.Config`` from a small validated settings object (shared by worker and backend).

Boundary: settings validation and config building only; it opens nothing. Zenoh's own defaults
stay in force except for what is set here, and a settings file holds only overrides.

Policy, enforced whatever a file says:

- multicast scouting is always off; gossip scouting is off unless ``gossip: true`` (useful only
  with routers across machines);
- listen endpoints are always explicit: ``tcp/<address>:<port>`` with a concrete address, never
  ``0.0.0.0``/``[::]`` (a zenoh peer without listen endpoints listens on every interface, so a
  peer without any is refused);
- ``listen``, ``connect``, ``mode`` and ``scouting`` are typed fields, not free ``overrides``.

Worker fallback (how a worker runs alone): the worker opens in peer mode with BOTH its connect
endpoint (the backend, ``tcp/127.0.0.1:7447``) and its own explicit listen endpoint
(``tcp/127.0.0.1:7448`` by default; one port per bench). ``connect/exit_on_failure`` is false, so
``zenoh.open`` succeeds when nothing listens at 7447 and zenoh keeps retrying the connect in the
background; a backend started later is joined within ``connect_retry_max_ms``, and tools can
reach a lone worker on its listen port. No second open, no probing of ports.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from realtime_worker.io import yaml_unique

BACKEND_ENDPOINT = "tcp/127.0.0.1:7447"
WORKER_LISTEN_ENDPOINT = "tcp/127.0.0.1:7448"

_ENDPOINT_RE = re.compile(r"tcp/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(?P<port>\d{1,5})")
_UNSPECIFIED = {"0.0.0.0", "[::]", "[0:0:0:0:0:0:0:0]"}
_TYPED_KEYS = ("mode", "connect", "listen", "scouting")


def _check_endpoint(ep: str, *, listen: bool) -> str:
    m = _ENDPOINT_RE.fullmatch(ep)
    if m is None:
        raise ValueError(f"endpoint {ep!r} must look like tcp/127.0.0.1:7447")
    port = int(m["port"])
    if not 0 <= port <= 65535:
        raise ValueError(f"endpoint {ep!r}: port {port} out of range")
    if m["host"] in _UNSPECIFIED:
        raise ValueError(f"endpoint {ep!r}: the unspecified address binds every interface; "
                         "give an explicit address such as 127.0.0.1")
    if not listen and port == 0:
        raise ValueError(f"connect endpoint {ep!r}: port 0 cannot be connected to")
    return ep


class ZenohSettings(BaseModel):
    """Zenoh settings of one process. ``overrides`` maps zenoh config paths to JSON values, e.g.
    ``{"transport/link/tx/queue/size/data": 4}``, for what the typed fields do not cover."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    mode: Literal["peer", "client"] = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    gossip: bool = False
    # Retry of connect endpoints in the background (a worker waiting for its backend).
    connect_retry_init_ms: int = Field(250, ge=10, le=60_000)
    connect_retry_max_ms: int = Field(1000, ge=10, le=600_000)
    # Link lease: a peer that stops answering without closing its socket (hung, SIGSTOP, cable)
    # is dropped after it; 1.5 s (keep-alive every lease/4) so the backend shows a hung worker
    # offline within 2 s. A killed process closes its socket: seen at once.
    lease_ms: int = Field(1500, ge=500, le=600_000)
    overrides: dict[str, Any] = Field(default_factory=dict)

    @field_validator("connect")
    @classmethod
    def _connect_ok(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(_check_endpoint(e, listen=False) for e in v)

    @field_validator("listen")
    @classmethod
    def _listen_ok(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(_check_endpoint(e, listen=True) for e in v)

    @field_validator("overrides")
    @classmethod
    def _overrides_ok(cls, v: dict[str, Any]) -> dict[str, Any]:
        for key, value in v.items():
            root = key.strip("/").split("/")[0]
            if root in _TYPED_KEYS:
                raise ValueError(f"override {key!r}: set {root!r} through its typed setting")
            try:
                json.dumps(value)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"override {key!r}: value is not JSON: {exc}") from exc
        return v

    @model_validator(mode="after")
    def _mode_ok(self) -> ZenohSettings:
        if self.mode == "peer" and not self.listen:
            raise ValueError("a zenoh peer needs explicit listen endpoints "
                             "(without them it listens on every interface)")
        if self.mode == "client" and self.listen:
            raise ValueError("a zenoh client does not listen; remove the listen endpoints")
        if self.mode == "client" and not self.connect:
            raise ValueError("a zenoh client needs at least one connect endpoint (a router)")
        if self.connect_retry_max_ms < self.connect_retry_init_ms:
            raise ValueError("connect_retry_max_ms must be >= connect_retry_init_ms")
        return self

    @classmethod
    def worker_default(cls, **changes: Any) -> ZenohSettings:
        """Connect to the backend, listen on the worker's own loopback port (see module doc)."""
        base: dict[str, Any] = {"connect": (BACKEND_ENDPOINT,),
                                "listen": (WORKER_LISTEN_ENDPOINT,)}
        return cls.model_validate({**base, **changes})

    @classmethod
    def backend_default(cls, **changes: Any) -> ZenohSettings:
        """Listen on tcp/127.0.0.1:7447 for workers; connect nowhere."""
        return cls.model_validate({"listen": (BACKEND_ENDPOINT,), **changes})

    @classmethod
    def from_yaml(cls, path: Path, default: ZenohSettings) -> ZenohSettings:
        """``default`` with the fields set in the YAML file at ``path`` replaced (the file
        holds only overrides; unknown fields are rejected)."""
        data = yaml_unique.safe_load(path.read_text()) or {}
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a mapping of zenoh settings")
        return cls.model_validate({**default.model_dump(), **data})


class ZenohEndpoints(BaseModel):
    """The ``zenoh:`` section of a bench file (``configs/benches/*.yaml``): where its worker
    connects (the backend) and listens (its own loopback port)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    connect: tuple[str, ...] = (BACKEND_ENDPOINT,)
    listen: tuple[str, ...] = (WORKER_LISTEN_ENDPOINT,)

    def settings(self) -> ZenohSettings:
        return ZenohSettings.worker_default(connect=self.connect, listen=self.listen)


def bench_file_endpoints(path: str | Path) -> ZenohEndpoints:
    """The ``zenoh:`` section of the bench file at ``path``, read on its own (the launcher
    checks the worker's ports before starting it; the worker validates the whole file).
    Raises OSError (unreadable) or ValueError naming the file (not YAML, bad section)."""
    p = Path(path)
    try:
        data = yaml_unique.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ValueError(f"bench config {p}: not valid YAML: {exc}") from None
    section = data.get("zenoh", {}) if isinstance(data, dict) else None
    if not isinstance(section, dict):
        raise ValueError(f"bench config {p}: expected a mapping for zenoh")
    return ZenohEndpoints.model_validate(section)


def build_config(settings: ZenohSettings) -> Any:
    """A ``zenoh.Config`` for ``settings`` (returns Any: zenoh ships no typed stubs for mypy)."""
    import zenoh  # imported here so the settings model is usable without zenoh

    cfg = zenoh.Config()

    def put(key: str, value: Any) -> None:
        cfg.insert_json5(key, json.dumps(value))

    put("mode", settings.mode)
    put("scouting/multicast/enabled", False)
    put("scouting/gossip/enabled", settings.gossip)
    put("connect/endpoints", list(settings.connect))
    put("connect/exit_on_failure", False)
    put("connect/retry", {"period_init_ms": settings.connect_retry_init_ms,
                          "period_max_ms": settings.connect_retry_max_ms,
                          "period_increase_factor": 2.0})
    put("listen/endpoints", list(settings.listen))
    # A listen port already in use must fail loudly at open, not leave a deaf process.
    put("listen/exit_on_failure", True)
    put("transport/link/tx/lease", settings.lease_ms)
    for key, value in settings.overrides.items():
        put(key.strip("/"), value)
    return cfg
