"""GET /api/health: liveness for compose healthchecks (no auth, no secrets)."""

from __future__ import annotations

import os

from fastapi import APIRouter

from backend.deps import ServicesDep
from backend.schemas import Health

router = APIRouter(prefix="/api", tags=["health"])


@router.get("/health", response_model=Health)
def health(svc: ServicesDep) -> Health:
    version = svc.repo.db.connect().execute(
        "SELECT MAX(version) FROM schema_migrations").fetchone()[0]
    alive = sum(1 for v in svc.fleet.views() if v.alive)
    stats = svc.link.stats
    return Health(status="ok", schema_version=int(version or 0), benches_alive=alive,
                  boot_id=svc.settings.boot_id, pid=os.getpid(),
                  zenoh_untrusted=stats.untrusted, zenoh_replayed=stats.replayed)
