"""Login throttling and bounded password hashing, against the real app and SQLite: failed
logins per account and per client address end in 429 with Retry-After (before the password
is checked, so the right one is refused too), and password checks beyond the hashing slots
get 503 instead of each taking 64 MiB at once."""

from __future__ import annotations

import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from tests.backend.conftest import Backend, backend, make_settings  # noqa: F401
from tests.helpers import free_port

pytestmark = pytest.mark.timeout(180)

PW = "secret-pass"


def _login(c: Any, name: str, password: str) -> Any:
    r = c.post("/api/auth/login", json={"username": name, "password": password})
    c.cookies.clear()
    return r


@pytest.fixture
def tuned(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Backend]:
    """A backend with the settings the test passes (indirect parametrize)."""
    port = free_port()
    settings = make_settings(tmp_path, port, **request.param)
    with TestClient(create_app(settings)) as client:
        yield Backend(client, settings, port)


def test_thirty_wrong_passwords_then_the_right_one_is_429(backend: Backend) -> None:  # noqa: F811
    codes = [_login(backend.client, "otto", f"wrong-{i}").status_code for i in range(30)]
    assert codes[:5] == [401] * 5, codes  # the account's burst
    assert set(codes[5:]) == {429}, codes
    r = _login(backend.client, "otto", PW)
    assert r.status_code == 429, r.text
    wait = int(r.headers["Retry-After"])
    assert wait > 0 and f"try again in {wait} s" in r.json()["detail"]
    assert "'otto'" in r.json()["detail"]
    # another account from the same client is not locked by otto's failures
    assert _login(backend.client, "vera", PW).status_code == 200


def test_failures_over_many_accounts_lock_the_client(backend: Backend) -> None:  # noqa: F811
    codes = [_login(backend.client, f"nobody{i}", "guess-pass").status_code for i in range(20)]
    assert codes == [401] * 20, codes
    r = _login(backend.client, "vera", PW)
    assert r.status_code == 429 and int(r.headers["Retry-After"]) > 0, r.text


@pytest.mark.parametrize("tuned", [{"login_account_burst": 2, "login_refill_s": 1.0}],
                         indirect=True)
def test_the_account_may_try_again_after_retry_after(tuned: Backend) -> None:
    c = tuned.client
    assert [_login(c, "otto", "nope-nope").status_code for _ in range(3)] == [401, 401, 429]
    r = _login(c, "otto", PW)
    assert r.status_code == 429
    time.sleep(int(r.headers["Retry-After"]) + 0.1)
    assert _login(c, "otto", PW).status_code == 200
    # a success clears the account's failures: its burst is whole again
    assert [_login(c, "otto", "nope-nope").status_code for _ in range(2)] == [401, 401]


@pytest.mark.parametrize("tuned", [{"login_hash_concurrency": 1, "login_hash_wait_s": 0.0}],
                         indirect=True)
def test_password_checks_beyond_the_hashing_slots_get_503(tuned: Backend) -> None:
    c = tuned.client
    with ThreadPoolExecutor(8) as pool:
        answers = list(pool.map(lambda _: _login(c, "vera", PW), range(16)))
    codes = sorted(r.status_code for r in answers)
    assert 200 in codes and 503 in codes, codes
    assert set(codes) <= {200, 503}, codes
    busy = next(r for r in answers if r.status_code == 503)
    assert busy.headers["Retry-After"] == "1" and "busy" in busy.json()["detail"]
