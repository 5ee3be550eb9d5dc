"""Build a ``zenoh.Config`` from a small validated settings object (shared by worker and backend).

Boundary: settings validation and config building only; it opens nothing. Zenoh's own defaults
stay in force except for what is set here, and a settings file holds only overrides.

Policy, enforced whatever a file says:

- multicast scouting is always off; gossip scouting is off unless ``gossip: true`` (useful only
  with routers across machines);
- endpoints are ``tcp/<host>:<port>`` or ``tls/<host>:<port>``; listen endpoints are always
  explicit (a zenoh peer or router without listen endpoints listens on every interface, so one
  without any is refused);
- an endpoint off loopback, connect or listen, is a link that leaves the machine: it must be
  ``tls/`` with mutual TLS (``tls`` settings, ``mutual: true``; certificates from ``python -m
  realtime_worker credentials certs``). Off loopback is every host that ``is_loopback`` does
  not name: interface addresses, host names other than ``localhost`` (a container's service
  name too: containers on one Docker network are different hosts), and the unspecified
  address ``0.0.0.0``/``[::]`` (it listens on every interface). ``tcp/`` is for loopback only;
- a process with a ``dictionary`` and no connect endpoints (every link is incoming: the
  backend alone, a router) applies the access control generated from the dictionary's
  identities (``zenoh_auth.access_control``);
- ``listen``, ``connect``, ``mode``, ``scouting``, ``transport/auth``, ``transport/link/tls``
  and ``access_control`` are typed fields, not free ``overrides``.

Unauthenticated sessions: a worker (``serve``) and the backend refuse to open a session without
credentials (``require_authenticated``) unless told to run unauthenticated on loopback: the
worker's ``zenoh.insecure_loopback: true`` (bench YAML) or ``--zenoh-insecure-loopback``, the
backend's ``HEVBENCH_ZENOH_INSECURE=loopback``; every endpoint must then be on loopback.

Modes: ``peer`` (default: the backend alone, workers connecting to it), ``client`` (of a site
router: with a router, backend and workers are its clients, since peers behind a router do not
see each other without gossip) and ``router`` (a Python session that routes, as the site router
does in tests).

Worker fallback (how a worker runs alone): the worker opens in peer mode with BOTH its connect
endpoint (the backend, ``tcp/127.0.0.1:7447``) and its own explicit listen endpoint
(``tcp/127.0.0.1:7448`` by default; one port per bench). ``connect/exit_on_failure`` is false, so
``zenoh.open`` succeeds when nothing listens at 7447 and zenoh keeps retrying the connect in the
background; a backend started later is joined within ``connect_retry_max_ms``, and tools can
reach a lone worker on its listen port. No second open, no probing of ports.
"""

from __future__ import annotations

import ipaddress
import json
import re
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from realtime_worker.io import yaml_unique, zenoh_auth

BACKEND_ENDPOINT = "tcp/127.0.0.1:7447"
WORKER_LISTEN_ENDPOINT = "tcp/127.0.0.1:7448"

_ENDPOINT_RE = re.compile(
    r"(?P<proto>tcp|tls)/(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(?P<port>\d{1,5})")
_UNSPECIFIED = {"0.0.0.0", "[::]", "[0:0:0:0:0:0:0:0]"}
_TYPED_KEYS = ("mode", "connect", "listen", "scouting", "access_control", "transport/auth",
               "transport/link/tls")


def _check_endpoint(ep: str, *, listen: bool) -> str:
    m = _ENDPOINT_RE.fullmatch(ep)
    if m is None:
        raise ValueError(f"endpoint {ep!r} must look like tcp/127.0.0.1:7447 or "
                         "tls/bench-pc.example.org:7447")
    port = int(m["port"])
    if not 0 <= port <= 65535:
        raise ValueError(f"endpoint {ep!r}: port {port} out of range")
    if not listen and m["host"] in _UNSPECIFIED:
        raise ValueError(f"connect endpoint {ep!r}: the unspecified address cannot be "
                         "connected to")
    if not listen and port == 0:
        raise ValueError(f"connect endpoint {ep!r}: port 0 cannot be connected to")
    return ep


def is_loopback(host: str) -> bool:
    """A host name or address that names this machine's loopback only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _on_loopback(ep: str) -> bool:
    m = _ENDPOINT_RE.fullmatch(ep)
    return is_loopback(m["host"]) if m else False


CERTS_COMMAND = ("python -m realtime_worker credentials certs --dir DIR --name IDENTITY "
                 "--host HOST")


def _check_off_loopback(ep: str, kind: str, tls: ZenohTls | None) -> None:
    """A link that leaves the machine: ``tls/`` with mutual TLS, or a ValueError naming ``ep``
    and the way to make the certificates."""
    if not ep.startswith("tls/"):
        wanted = "tls/" + ep.removeprefix("tcp/")
        raise ValueError(
            f"{kind} endpoint {ep!r} is off loopback: links that leave the machine must be "
            f"tls/ with mutual TLS: use {wanted!r} with the tls settings, or an identity "
            f"folder with the certificates that `{CERTS_COMMAND}` makes; tcp/ is for "
            "loopback only (127.0.0.1, localhost)")
    if tls is None or not tls.mutual:
        raise ValueError(
            f"{kind} endpoint {ep!r} is off loopback: it needs mutual TLS (tls.mutual: true; "
            f"certificates from `{CERTS_COMMAND}`)")


class ZenohTls(BaseModel):
    """TLS of ``tls/`` endpoints: the CA that signed every hevbench certificate, and this
    process's own certificate and key (used when it listens and when it connects). ``mutual``
    makes a listener require a client certificate signed by the CA."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    root_ca: Path
    certificate: Path
    private_key: Path
    mutual: bool = True
    # The connected host name must be in the listener certificate's subjectAltName.
    verify_name: bool = True


class ZenohSettings(BaseModel):
    """Zenoh settings of one process. ``overrides`` maps zenoh config paths to JSON values, e.g.
    ``{"transport/link/tx/queue/size/data": 4}``, for what the typed fields do not cover."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    mode: Literal["peer", "client", "router"] = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    # usrpwd: this process's "user:password" file (sent when it connects), and the dictionary
    # of who may connect to its listen endpoints (zenoh_auth module doc)
    credentials: Path | None = None
    dictionary: Path | None = None
    tls: ZenohTls | None = None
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
            path = key.strip("/")
            typed = next((t for t in _TYPED_KEYS if path == t or path.startswith(t + "/")
                          or t.startswith(path + "/")), None)
            if typed is not None:
                raise ValueError(f"override {key!r}: set {typed!r} through its typed setting")
            try:
                json.dumps(value)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"override {key!r}: value is not JSON: {exc}") from exc
        return v

    @model_validator(mode="after")
    def _mode_ok(self) -> ZenohSettings:
        if self.mode != "client" and not self.listen:
            raise ValueError(f"a zenoh {self.mode} needs explicit listen endpoints "
                             "(without them it listens on every interface)")
        if self.mode == "client" and self.listen:
            raise ValueError("a zenoh client does not listen; remove the listen endpoints")
        if self.mode == "client" and not self.connect:
            raise ValueError("a zenoh client needs at least one connect endpoint (a router)")
        if self.connect_retry_max_ms < self.connect_retry_init_ms:
            raise ValueError("connect_retry_max_ms must be >= connect_retry_init_ms")
        self._auth_ok()
        return self

    def _auth_ok(self) -> None:
        if any(e.startswith("tls/") for e in self.connect + self.listen) and self.tls is None:
            raise ValueError("tls/ endpoints need the tls settings (root_ca, certificate, "
                             "private_key)")
        for kind, endpoints in (("connect", self.connect), ("listen", self.listen)):
            for ep in endpoints:
                if not _on_loopback(ep):
                    _check_off_loopback(ep, kind, self.tls)

    @property
    def applies_access_control(self) -> bool:
        """Every link is incoming and authenticated by the dictionary (module doc)."""
        return self.dictionary is not None and not self.connect and self.mode != "client"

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
    def from_backend(cls, settings: Any) -> ZenohSettings:
        """The zenoh settings of the backend's ``HEVBENCH_ZENOH_*`` fields
        (``backend.settings.Settings``); a client does not listen."""
        fields: dict[str, Any] = {
            "mode": settings.zenoh_mode, "connect": tuple(settings.zenoh_connect),
            "listen": () if settings.zenoh_mode == "client" else tuple(settings.zenoh_listen)}
        if settings.zenoh_identity is not None:
            fields.update(zenoh_auth.identity_settings(settings.zenoh_identity))
        fields.update({k: v for k in ("credentials", "dictionary", "tls")
                       if (v := getattr(settings, f"zenoh_{k}")) is not None})
        return cls.model_validate(fields)

    @classmethod
    def from_yaml(cls, path: Path, default: ZenohSettings) -> ZenohSettings:
        """``default`` with the fields set in the YAML file at ``path`` replaced (the file
        holds only overrides; unknown fields are rejected)."""
        data = yaml_unique.safe_load(path.read_text()) or {}
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a mapping of zenoh settings")
        return cls.model_validate({**default.model_dump(), **data})


INSECURE_LOOPBACK = "loopback"  # the backend's HEVBENCH_ZENOH_INSECURE value


def require_authenticated(settings: ZenohSettings, insecure_loopback: bool, who: str) -> None:
    """Refuse a worker's or backend's session that any local program could join: it must
    have credentials (and a dictionary on its listen endpoints), or run unauthenticated by
    explicit choice (``insecure_loopback``) with every endpoint on loopback."""
    endpoints = settings.connect + settings.listen
    if insecure_loopback:
        off = [e for e in endpoints if not _on_loopback(e)]
        if off:
            raise ValueError(f"{who}: unauthenticated zenoh is allowed on loopback only, "
                             f"not on {', '.join(off)}")
        return
    if settings.credentials is None or (settings.listen and settings.dictionary is None):
        raise ValueError(
            f"{who}: no zenoh credentials (usrpwd and dictionary): give the identity folder "
            "made by `python -m realtime_worker credentials init` (`make run` makes them), "
            "or run unauthenticated on loopback by explicit choice (worker: "
            "--zenoh-insecure-loopback or zenoh.insecure_loopback: true; backend: "
            f"HEVBENCH_ZENOH_INSECURE={INSECURE_LOOPBACK})")


class ZenohEndpoints(BaseModel):
    """The ``zenoh:`` section of a bench file (``configs/benches/*.yaml``): where its worker
    connects (the backend) and listens (its own loopback port)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    mode: Literal["peer", "client"] = "peer"
    connect: tuple[str, ...] = (BACKEND_ENDPOINT,)
    listen: tuple[str, ...] = (WORKER_LISTEN_ENDPOINT,)
    # A credentials folder of one identity (``credentials init``): usrpwd, dictionary, TLS
    # files; or the files one by one.
    identity: Path | None = None
    credentials: Path | None = None
    dictionary: Path | None = None
    tls: ZenohTls | None = None
    # Serve without credentials, on loopback only (``require_authenticated``).
    insecure_loopback: bool = False

    @model_validator(mode="after")
    def _valid(self) -> ZenohEndpoints:
        self.settings()
        return self

    def settings(self) -> ZenohSettings:
        fields: dict[str, Any] = {"mode": self.mode, "connect": self.connect,
                                  "listen": () if self.mode == "client" else self.listen}
        if self.identity is not None:
            fields.update(zenoh_auth.identity_settings(self.identity))
        fields.update({k: v for k, v in (("credentials", self.credentials),
                                         ("dictionary", self.dictionary),
                                         ("tls", self.tls)) if v is not None})
        return ZenohSettings.worker_default(**fields)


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
    if settings.credentials is not None:
        user, password = zenoh_auth.read_credentials(settings.credentials)
        put("transport/auth/usrpwd/user", user)
        put("transport/auth/usrpwd/password", password)
    if settings.dictionary is not None:
        users = zenoh_auth.dictionary_users(settings.dictionary)  # checked before zenoh reads it
        put("transport/auth/usrpwd/dictionary_file", str(settings.dictionary))
        if settings.applies_access_control:
            put("access_control", zenoh_auth.access_control(users))
    if settings.tls is not None:
        t = settings.tls
        for f in (t.root_ca, t.certificate, t.private_key):
            if not f.is_file():
                raise zenoh_auth.CredentialsError(f"zenoh tls: no file {f}")
        put("transport/link/tls", {
            "root_ca_certificate": str(t.root_ca), "enable_mtls": t.mutual,
            "listen_certificate": str(t.certificate), "listen_private_key": str(t.private_key),
            "connect_certificate": str(t.certificate), "connect_private_key": str(t.private_key),
            "verify_name_on_connect": t.verify_name})
    for key, value in settings.overrides.items():
        put(key.strip("/"), value)
    return cfg
