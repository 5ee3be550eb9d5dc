"""`python -m backend`: run the backend alone (uvicorn, settings from HEVBENCH_* env)."""

from __future__ import annotations

import logging
import sys

import uvicorn

from backend.app import create_app
from backend.security import first_login_handoff_line
from backend.settings import BindRefused, Settings


def _hand_over(url: str | None) -> None:
    print(first_login_handoff_line(url), flush=True)


def main() -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    settings = Settings()
    try:
        # under the launcher, which prints the first-login link last
        app = create_app(settings, on_first_login=_hand_over
                         if settings.first_login_handoff else None)
    except (BindRefused, ValueError) as exc:  # ValueError: zenoh settings or credentials
        print(f"hevbench backend: {exc}", file=sys.stderr)
        return 2
    uvicorn.run(app, host=settings.host, port=settings.port, log_level="info")
    return 0


if __name__ == "__main__":
    sys.exit(main())
