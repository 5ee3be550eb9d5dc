"""Browser-facing protections on every response and request, and tokens kept out of logs.

Boundary: pure ASGI middleware plus one logging filter; no app knowledge beyond settings.

- `SecurityHeaders`: a Content-Security-Policy (the console loads its own scripts, styles
  and frames only; a route that sets its own policy, like the relayed Rerun viewer, keeps
  it), framing by this origin only (`frame-ancestors 'self'`, X-Frame-Options SAMEORIGIN),
  `nosniff` and no Referer sent anywhere.
- `OriginCheck`: a state-changing request (not GET/HEAD/OPTIONS) or a WebSocket whose
  `Origin` is another site's is refused (403 / close 4403), whatever the auth mode; with
  auth disabled, such requests must also name a loopback host (or an allowed one) in `Host`,
  which stops a web page from reaching the open backend through DNS rebinding. Requests
  without `Origin` (scripts, curl) pass the origin rule.
- `RedactTokens`: a logging filter that replaces the value of every `token=` query
  parameter in uvicorn's access and WebSocket log lines by `***`.
"""

from __future__ import annotations

import json
import logging
import re
from typing import Any
from urllib.parse import urlsplit

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from backend.settings import Settings
from realtime_worker.io.zenoh_config import is_loopback

CONSOLE_CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; "
               "img-src 'self' data: blob:; connect-src 'self'; frame-src 'self'; "
               "object-src 'none'; base-uri 'none'; form-action 'self'; "
               "frame-ancestors 'self'")
# Swagger UI's page starts itself with an inline script.
DOCS_CSP = CONSOLE_CSP.replace("script-src 'self'", "script-src 'self' 'unsafe-inline'")
_HEADERS = ((b"x-frame-options", b"SAMEORIGIN"), (b"x-content-type-options", b"nosniff"),
            (b"referrer-policy", b"no-referrer"))
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


class SecurityHeaders:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        csp = (DOCS_CSP if scope["path"] == "/docs" else CONSOLE_CSP).encode()

        async def with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers") or [])
                names = {name.lower() for name, _ in headers}
                headers += [(n, v) for n, v in _HEADERS if n not in names]
                if b"content-security-policy" not in names:
                    headers.append((b"content-security-policy", csp))
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, with_headers)


def _host_name(netloc: str) -> str:
    """`host` of `host[:port]` (IPv6 in brackets)."""
    return (urlsplit(f"//{netloc}").hostname or "").lower()


class OriginCheck:
    def __init__(self, app: ASGIApp, settings: Settings) -> None:
        self.app = app
        self.check_host = settings.auth_disabled
        self.allowed_hosts = {h.lower() for h in settings.allowed_hosts}
        self.allowed_origins = {o.lower().rstrip("/") for o in settings.allowed_origins}

    def problem(self, scope: Scope) -> str | None:
        """Why this request is refused, or None."""
        headers = {k.decode("latin-1").lower(): v.decode("latin-1")
                   for k, v in scope.get("headers") or []}
        host = headers.get("host", "")
        if self.check_host:
            name = _host_name(host)
            if not (is_loopback(name) or name in self.allowed_hosts):
                return (f"Host {host!r} is not a loopback name: with auth disabled only "
                        "127.0.0.1/localhost (or HEVBENCH_ALLOWED_HOSTS) may change state")
        origin = headers.get("origin")
        if origin is None:
            return None
        if origin.lower().rstrip("/") in self.allowed_origins:
            return None
        if urlsplit(origin).netloc.lower() != host.lower() or not host:
            return (f"Origin {origin!r} is not this site ({host!r}): cross-site requests are "
                    "refused (HEVBENCH_ALLOWED_ORIGINS lists other origins)")
        return None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope["type"]
        if kind == "websocket" or (kind == "http" and scope["method"] not in SAFE_METHODS):
            why = self.problem(scope)
            if why is not None:
                await _refuse(kind, why, receive, send)
                return
        await self.app(scope, receive, send)


async def _refuse(kind: str, why: str, receive: Receive, send: Send) -> None:
    if kind == "websocket":
        await receive()  # websocket.connect
        await send({"type": "websocket.close", "code": 4403, "reason": why[:120]})
        return
    data = json.dumps({"detail": why}).encode()
    await send({"type": "http.response.start", "status": 403,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(data)).encode())]})
    await send({"type": "http.response.body", "body": data})


_TOKEN = re.compile(r"(?<=[?&]token=)[^&\s\"]+")


class RedactTokens(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.args, tuple):
            record.args = tuple(_TOKEN.sub("***", a) if isinstance(a, str) else a
                                for a in record.args)
        elif isinstance(record.msg, str):
            record.msg = _TOKEN.sub("***", record.msg)
        return True


def redact_server_logs() -> None:
    """Install `RedactTokens` on uvicorn's access log and its error log (which carries the
    WebSocket lines); idempotent."""
    for name in ("uvicorn.access", "uvicorn.error"):
        logger: Any = logging.getLogger(name)
        if not any(isinstance(f, RedactTokens) for f in logger.filters):
            logger.addFilter(RedactTokens())
