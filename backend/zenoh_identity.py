"""The backend's zenoh identity by default: with no credentials configured (and no explicit
``HEVBENCH_ZENOH_INSECURE=loopback``), the backend and the workers the launcher starts get
their credentials at first start in ``<data_dir>/zenoh/`` (one folder per identity, files
0600, kept on restart; ``realtime_worker.io.zenoh_auth``).

The backend reads its dictionary when it opens its zenoh session: a worker identity made
later (``python -m realtime_worker credentials init --dir data/zenoh --bench NAME``) may
connect once the backend restarts.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from backend.settings import Settings
from realtime_worker.io import zenoh_auth

BACKEND_IDENTITY = "backend"


def credentials_dir(settings: Settings) -> Path:
    return settings.data_dir / "zenoh"


def configured(settings: Settings) -> bool:
    """The zenoh identity is the user's choice (given, or unauthenticated on purpose)."""
    return settings.zenoh_insecure is not None or any(
        v is not None for v in (settings.zenoh_identity, settings.zenoh_credentials,
                                settings.zenoh_dictionary, settings.zenoh_tls))


def with_default_identity(settings: Settings, benches: Sequence[str] = ()) -> Settings:
    """``settings`` with the default identity folder of the backend, its credentials (and
    those of the workers of ``benches``) created when missing; unchanged when `configured`."""
    if configured(settings):
        return settings
    folder = credentials_dir(settings)
    zenoh_auth.init_credentials(
        folder, [BACKEND_IDENTITY, *(zenoh_auth.worker_identity(b) for b in benches)])
    return settings.model_copy(update={"zenoh_identity": folder / BACKEND_IDENTITY})
