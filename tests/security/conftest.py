"""Fixtures of the security tests (helpers in tests/security/zauth_stack.py)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.backend.conftest import Backend
from tests.security.zauth_stack import authenticated_backend


@pytest.fixture
def auth_backend(tmp_path: Path) -> Iterator[Backend]:
    """The backend app with zenoh identity ``backend`` (usrpwd + access control on its
    listener); ``b.creds`` is the credentials folder, ``b.start_real_worker(zenoh=
    worker_zenoh(b))`` starts the real worker as ``worker-virtual``."""
    with authenticated_backend(tmp_path) as b:
        yield b
