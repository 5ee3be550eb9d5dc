"""Small routes the browser console needs: the Rerun web viewer, and alarm acks.

Boundary: reads settings, relays the Rerun web viewer's static files, and writes one event per
acknowledgement (repository + live hub, so every open console sees it); no worker rpc
(acknowledging does not clear the worker's alarm).

The web viewer is relayed at /api/viewer/web/ with a Content-Security-Policy that lets it talk
only to this origin (its live stream comes through the backend too: routers/rerun_proxy.py):
served straight from Rerun's port it fetches a web font, a GitHub release check, an examples
manifest and sends analytics to rerun.io from the operator's browser (seen in tests/ui),
which offline benches must not do.
"""

from __future__ import annotations

import re
import time
from typing import Annotated

import httpx
from fastapi import APIRouter, HTTPException, Path, Response, status
from pydantic import BaseModel, Field

from backend.deps import Operator, ServicesDep, Viewer, checked_name
from backend.schemas import Message, Strict

router = APIRouter(prefix="/api", tags=["ui"])


class ViewerOut(BaseModel):
    enabled: bool
    # The viewer page; the console appends `&url=` the stream or file to open
    # (`rerun+<its own origin>/proxy` for the live view).
    web_url: str | None


class AckIn(Strict):
    name: str = Field(min_length=1, max_length=200)


# persist=false: the viewer starts from the recording's layout, not a stored one;
# hide_welcome_screen: no page advertising Rerun and fetching its examples from the internet.
VIEWER_PAGE = "/api/viewer/web/index.html?persist=false&hide_welcome_screen"


@router.get("/viewer", response_model=ViewerOut)
def viewer(_: Viewer, svc: ServicesDep) -> ViewerOut:
    if not svc.settings.rerun_enabled:
        return ViewerOut(enabled=False, web_url=None)
    return ViewerOut(enabled=True, web_url=VIEWER_PAGE)


_EXTERNAL_LINK = re.compile(rb"<link[^>]+href=[\"']https?://[^>]*>", re.IGNORECASE)
# The viewer's files do not change while its process runs: keep them once fetched.
_cache: dict[str, tuple[bytes, str]] = {}


# wasm + its blob workers; every connection to this origin (the page, its stream, replay files).
VIEWER_CSP = ("default-src 'self'; script-src 'self' 'unsafe-inline' 'wasm-unsafe-eval'; "
              "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
              "font-src 'self' data:; connect-src 'self'; worker-src 'self' blob:; "
              "frame-ancestors 'self'")


@router.get("/viewer/web/{path:path}", include_in_schema=False)
async def viewer_files(path: str, _: Viewer, svc: ServicesDep) -> Response:
    s = svc.settings
    if not s.rerun_enabled:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "the Rerun viewer is disabled")
    if not path or ".." in path or path.startswith("/"):
        path = "index.html"
    if path not in _cache:
        upstream = f"http://127.0.0.1:{s.rerun_web_port}/{path}"
        try:
            async with httpx.AsyncClient(timeout=30.0) as client:
                r = await client.get(upstream)
        except httpx.HTTPError as exc:
            raise HTTPException(status.HTTP_502_BAD_GATEWAY,
                                f"Rerun web viewer not reachable: {exc}") from exc
        if r.status_code != 200:
            raise HTTPException(r.status_code, f"Rerun web viewer: {path} not found")
        body = r.content
        if path == "index.html":
            # The page links a web font (the viewer draws its own); drop links to other hosts.
            body = _EXTERNAL_LINK.sub(b"", body)
        _cache[path] = (body, r.headers.get("content-type", "application/octet-stream"))
    body, media_type = _cache[path]
    return Response(body, media_type=media_type,
                    headers={"Content-Security-Policy": VIEWER_CSP,
                             "Cache-Control": "private, max-age=3600"})


@router.post("/benches/{bench}/alarms/ack", response_model=Message)
def ack_alarm(bench: Annotated[str, Path(min_length=1, max_length=64)], body: AckIn,
              user: Operator, svc: ServicesDep) -> Message:
    checked_name(bench, "bench")
    view = svc.fleet.view(bench)
    run_id = view.status.get("run_id") if view is not None else None
    text = f"alarm {body.name} acknowledged by {user.username}"
    svc.repo.add_event(bench, str(run_id) if run_id else None, "ack", text,
                       data={"name": body.name, "by": user.username})
    svc.hub.add_event(bench, {"kind": "ack", "severity": "info", "message": text,
                              "t_s": None, "run_id": run_id, "name": body.name,
                              "by": user.username, "wall_time": time.time()})
    return Message(message=text)
