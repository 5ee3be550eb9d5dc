"""The Rerun web viewer's live stream through the backend's own origin, for logged-in users.

Boundary: a relay, no Rerun import. The web viewer opens `rerun+http(s)://<origin>/proxy` by
POSTing gRPC-web calls to `<origin>/<service>/<method>` (rerun 0.41 takes no path prefix
before `/proxy`, so the route sits at the root). Of the Rerun proxy's methods the viewer
uses only `ReadMessages` (server streaming: the buffered history, then live data for as
long as it stays open); that one is relayed, for any role from viewer up, to the Rerun
process on loopback. `WriteMessages`, `ReadTables` and `WriteTable` are refused (403), so
nobody can log into the live recording (a fake alarm) or read other tables through here.

The response streams as the proxy sends it (nothing buffered); the stream ends when the
browser leaves, when Rerun ends it (a new run restarts Rerun), or within `SESSION_CHECK_S`
of the session ending (logout, disabled account, password reset), as the live WebSocket does.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable

import httpx
from fastapi import APIRouter, HTTPException, Request, Response, status
from fastapi.responses import StreamingResponse
from starlette.types import Receive, Scope, Send

from backend.deps import ServicesDep, Viewer, request_user
from backend.repos import Role

SERVICE = "rerun.sdk_comms.v1alpha1.MessageProxyService"
READ_METHODS = frozenset({"ReadMessages"})
SESSION_CHECK_S = 1.0
# Request headers the gRPC-web call needs (never the session cookie or Authorization).
_REQUEST_HEADERS = ("content-type", "accept", "x-grpc-web", "x-user-agent", "grpc-timeout",
                    "grpc-encoding", "grpc-accept-encoding")
# Response headers not passed on: hop-by-hop ones, the length (we re-chunk), and CORS grants
# (the relay is same-origin; no other site may read the stream).
_DROPPED = frozenset({"connection", "keep-alive", "transfer-encoding", "content-length",
                      "date", "server"})

router = APIRouter(tags=["viewer"])


class _Relayed(StreamingResponse):
    """A streaming response that closes the upstream call and its client when it ends, however
    it ends (finished, browser gone, cancelled)."""

    def __init__(self, chunks: AsyncIterator[bytes], upstream: httpx.Response,
                 client: httpx.AsyncClient) -> None:
        headers = {k: v for k, v in upstream.headers.items()
                   if k.lower() not in _DROPPED and not k.lower().startswith("access-control-")}
        super().__init__(chunks, status_code=upstream.status_code, headers=headers)
        self.upstream = upstream
        self.client = client

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await super().__call__(scope, receive, send)
        finally:
            await self.upstream.aclose()
            await self.client.aclose()


async def _chunks(upstream: httpx.Response, allowed: Callable[[], bool]
                  ) -> AsyncIterator[bytes]:
    """The upstream body as it arrives, while `allowed()` (checked every `SESSION_CHECK_S`,
    also when the stream is idle). Starlette stops it when the browser leaves."""
    body = upstream.aiter_raw()
    pending: asyncio.Future[bytes] = asyncio.ensure_future(anext(body))
    loop = asyncio.get_running_loop()
    checked = loop.time()
    try:
        while True:
            done, _ = await asyncio.wait({pending}, timeout=SESSION_CHECK_S)
            if loop.time() - checked >= SESSION_CHECK_S or not done:
                checked = loop.time()
                if not allowed():
                    return
            if not done:
                continue
            try:
                chunk = pending.result()
            except (StopAsyncIteration, httpx.HTTPError):
                return  # Rerun ended the stream (or went away for a restart)
            yield chunk
            pending = asyncio.ensure_future(anext(body))
    finally:
        pending.cancel()
        with contextlib.suppress(asyncio.CancelledError, StopAsyncIteration, httpx.HTTPError):
            await pending


@router.post(f"/{SERVICE}/{{method}}", include_in_schema=False)
async def relay(method: str, request: Request, _: Viewer, svc: ServicesDep) -> Response:
    s = svc.settings
    if not s.rerun_enabled:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "the Rerun viewer is disabled")
    if method not in READ_METHODS:
        raise HTTPException(status.HTTP_403_FORBIDDEN,
                            f"{SERVICE}/{method} is not relayed: the viewer may only read "
                            f"({', '.join(sorted(READ_METHODS))})",
                            headers={"grpc-status": "7", "grpc-message": "read only"})
    headers = {k: v for k, v in request.headers.items() if k.lower() in _REQUEST_HEADERS}
    # No read timeout: a live stream is quiet between runs for as long as nobody starts one.
    client = httpx.AsyncClient(timeout=httpx.Timeout(10.0, read=None))
    upstream_url = f"http://{s.rerun_bind}:{s.rerun_grpc_port}/{SERVICE}/{method}"
    try:
        upstream = await client.send(
            client.build_request("POST", upstream_url, headers=headers,
                                 content=request.stream()), stream=True)
    except httpx.HTTPError as exc:
        await client.aclose()
        raise HTTPException(status.HTTP_502_BAD_GATEWAY,
                            f"the Rerun proxy is not reachable (restarting for a new run?): "
                            f"{exc.__class__.__name__}",
                            headers={"grpc-status": "14", "grpc-message": "unavailable"}
                            ) from exc

    def allowed() -> bool:
        user = request_user(request, svc)
        return user is not None and user.role.at_least(Role.viewer)

    return _Relayed(_chunks(upstream, allowed), upstream, client)
