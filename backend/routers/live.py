"""WebSocket /api/benches/{bench}/live: status + decimated channels at ~20 Hz per client.

Each client has one sender loop, woken by the `LiveHub` on change, that sends the newest
frame: channel updates at most `live_rate_hz`, status changes and events at once. Nothing is
queued per client, so a slow client gets fewer, newer frames. Frames are JSON-encoded once
per version by the hub (`LiveHub.frame_text`) and the same text goes to every client there.
Auth: session cookie, bearer header or `?token=`; close code 4401 (not logged in), 4400 (bad
bench name). The session is checked again every `SESSION_CHECK_S`: a logout, a disabled account
or a password reset closes an open socket with 4401 too.
"""

from __future__ import annotations

import asyncio
import contextlib

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from backend.deps import Services, websocket_user
from realtime_worker import contract as c

router = APIRouter(prefix="/api/benches", tags=["live"])
SESSION_CHECK_S = 1.0


@router.websocket("/{bench}/live")
async def live(websocket: WebSocket, bench: str) -> None:
    svc: Services = websocket.app.state.services
    user = websocket_user(websocket)
    if user is None:
        await websocket.close(code=4401, reason="not logged in")
        return
    if not c.BENCH_RE.fullmatch(bench):
        await websocket.close(code=4400, reason="invalid bench name")
        return
    await websocket.accept()
    period_s = 1.0 / svc.settings.live_rate_hz

    async def drain() -> None:
        # Clients may send pings; we only need to notice that they left.
        with contextlib.suppress(WebSocketDisconnect):
            while True:
                await websocket.receive_text()

    reader = asyncio.create_task(drain())
    loop = asyncio.get_running_loop()
    wake = asyncio.Event()
    svc.hub.subscribe(bench, loop, wake)
    version, event_seq = -1, 0
    last_send = -period_s
    checked = loop.time()
    try:
        while not reader.done():
            if loop.time() - checked >= SESSION_CHECK_S:
                checked = loop.time()
                if websocket_user(websocket) is None:
                    await websocket.close(code=4401, reason="session ended")
                    break
            wake.clear()
            got = svc.hub.frame_text(bench, version, event_seq)
            if got is not None:
                early_s = last_send + period_s - loop.time()
                if early_s > 0 and not got[2]:
                    # channel-only change: keep to the rate, unless something urgent comes
                    waiter = asyncio.create_task(wake.wait())
                    await asyncio.wait({reader, waiter}, timeout=early_s,
                                       return_when=asyncio.FIRST_COMPLETED)
                    waiter.cancel()
                    continue
                version, event_seq, _, text = got
                await websocket.send_text(text)  # the same str for every client at `version`
                last_send = loop.time()
                continue
            waiter = asyncio.create_task(wake.wait())
            await asyncio.wait({reader, waiter}, timeout=1.0,
                               return_when=asyncio.FIRST_COMPLETED)
            waiter.cancel()
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        svc.hub.unsubscribe(bench, loop, wake)
        reader.cancel()
        with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, RuntimeError):
            await reader
