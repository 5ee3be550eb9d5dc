"""`python -m backend`: run the backend alone (uvicorn, settings from HEVBENCH_* env)."""

from __future__ import annotations

import logging
import ssl
import sys

import uvicorn

from backend.app import create_app
from backend.security import first_login_handoff_line
from backend.settings import BindRefused, Settings


def _hand_over(url: str | None) -> None:
    print(first_login_handoff_line(url), flush=True)


def _tls_files(settings: Settings) -> tuple[str | None, str | None]:
    """uvicorn's HTTPS certificate and key (None, None: plain HTTP), checked to load together."""
    if settings.tls_cert is None or settings.tls_key is None:
        return None, None
    try:
        ssl.create_default_context(ssl.Purpose.CLIENT_AUTH).load_cert_chain(
            settings.tls_cert, settings.tls_key)
    except (OSError, ssl.SSLError) as exc:
        raise ValueError(f"HTTPS certificate {settings.tls_cert} / key {settings.tls_key}: "
                         f"{exc}") from None
    return str(settings.tls_cert), str(settings.tls_key)


def main() -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    try:
        settings = Settings()
        cert, key = _tls_files(settings)
        # under the launcher, which prints the first-login link last
        app = create_app(settings, on_first_login=_hand_over
                         if settings.first_login_handoff else None)
    except (BindRefused, ValueError) as exc:  # ValueError: settings, zenoh or credentials
        print(f"hevbench backend: {exc}", file=sys.stderr)
        return 2
    uvicorn.run(app, host=settings.host, port=settings.port, log_level="info",
                ssl_certfile=cert, ssl_keyfile=key)
    return 0


if __name__ == "__main__":
    sys.exit(main())
