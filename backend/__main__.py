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


def _tls_files(settings: Settings) -> dict[str, str]:
    """uvicorn's HTTPS arguments: the certificate and key, checked to load together."""
    if settings.tls_cert is None or settings.tls_key is None:
        return {}
    try:
        ssl.create_default_context(ssl.Purpose.CLIENT_AUTH).load_cert_chain(
            settings.tls_cert, settings.tls_key)
    except (OSError, ssl.SSLError) as exc:
        raise ValueError(f"HTTPS certificate {settings.tls_cert} / key {settings.tls_key}: "
                         f"{exc}") from None
    return {"ssl_certfile": str(settings.tls_cert), "ssl_keyfile": str(settings.tls_key)}


def main() -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    try:
        settings = Settings()
        tls = _tls_files(settings)
        # under the launcher, which prints the first-login link last
        app = create_app(settings, on_first_login=_hand_over
                         if settings.first_login_handoff else None)
    except (BindRefused, ValueError) as exc:  # ValueError: settings, zenoh or credentials
        print(f"hevbench backend: {exc}", file=sys.stderr)
        return 2
    uvicorn.run(app, host=settings.host, port=settings.port, log_level="info", **tls)
    return 0


if __name__ == "__main__":
    sys.exit(main())
