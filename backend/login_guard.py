"""Login throttling and the bound on concurrent password hashing.

Boundary: in-memory, no HTTP. `FailureLimiter` is a token bucket per key (an account name, a
client address) that only failed attempts drain: `burst` failures at once, then one more per
`refill_s`; while a key's bucket is empty the attempt is refused before any password is
checked. `HashGate` lets at most `concurrency` argon2 computations (64 MiB each) run at once:
a burst of logins waits for a slot instead of taking the backend's memory and the machine's
cores from the real-time worker. State lives in the process: a restart forgets it.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

from backend.settings import Settings

# Buckets kept at most; full buckets are dropped first (they hold no information).
MAX_KEYS = 100_000


class HashBusy(RuntimeError):
    """No hashing slot came free in time."""


class FailureLimiter:
    def __init__(self, burst: int, refill_s: float) -> None:
        self.burst = float(burst)
        self.refill_s = refill_s
        self._buckets: dict[str, tuple[float, float]] = {}  # key -> (tokens, at)
        self._lock = threading.Lock()

    def _tokens(self, key: str, now: float) -> float:
        tokens, at = self._buckets.get(key, (self.burst, now))
        return min(self.burst, tokens + (now - at) / self.refill_s)

    def retry_after_s(self, key: str) -> float:
        """0 when `key` may try now, else the seconds until it may."""
        now = time.monotonic()
        with self._lock:
            tokens = self._tokens(key, now)
        return 0.0 if tokens >= 1.0 else (1.0 - tokens) * self.refill_s

    def fail(self, key: str) -> None:
        now = time.monotonic()
        with self._lock:
            if len(self._buckets) >= MAX_KEYS:
                self._forget_full(now)
            self._buckets[key] = (max(0.0, self._tokens(key, now) - 1.0), now)

    def reset(self, key: str) -> None:
        with self._lock:
            self._buckets.pop(key, None)

    def _forget_full(self, now: float) -> None:
        for key in [k for k in self._buckets if self._tokens(k, now) >= self.burst]:
            del self._buckets[key]
        if len(self._buckets) >= MAX_KEYS:  # all recently failed: drop the oldest half
            for key in sorted(self._buckets, key=lambda k: self._buckets[k][1])[:MAX_KEYS // 2]:
                del self._buckets[key]


class HashGate:
    def __init__(self, concurrency: int, wait_s: float) -> None:
        self._slots = threading.BoundedSemaphore(concurrency)
        self.wait_s = wait_s

    @contextmanager
    def slot(self) -> Iterator[None]:
        if not self._slots.acquire(timeout=self.wait_s):
            raise HashBusy(f"password checks are busy (more than {self.wait_s:g} s queued)")
        try:
            yield
        finally:
            self._slots.release()


class LoginGuard:
    """The limits one backend applies to logins and password checks."""

    def __init__(self, settings: Settings) -> None:
        self.accounts = FailureLimiter(settings.login_account_burst, settings.login_refill_s)
        self.clients = FailureLimiter(settings.login_client_burst, settings.login_refill_s)
        self.hashing = HashGate(settings.login_hash_concurrency, settings.login_hash_wait_s)

    def retry_after_s(self, account: str, client: str) -> int:
        """Whole seconds before this account may be tried from this client (0: now)."""
        wait = max(self.accounts.retry_after_s(account.lower()),
                   self.clients.retry_after_s(client))
        return math.ceil(wait) if wait > 0 else 0

    def failed(self, account: str, client: str) -> None:
        self.accounts.fail(account.lower())
        self.clients.fail(client)

    def succeeded(self, account: str) -> None:
        self.accounts.reset(account.lower())
