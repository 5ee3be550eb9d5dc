"""Passwords (argon2id), opaque session tokens (stored as SHA-256), first-start bootstrap,
signed links for one file.

Boundary: no HTTP. Tokens are random 32-byte URL-safe strings; only their hash is stored, so a
leaked database does not leak live sessions. A signed link (`LinkSigner`) grants reading one
thing (e.g. one run's replay file) until it expires; its key lives in the backend's memory
only, so a restart voids every link.
"""

from __future__ import annotations

import functools
import hashlib
import hmac
import secrets
import time

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError

from backend.repos import Repo, Role, User
from backend.settings import Settings

_HASHER = PasswordHasher()
ONE_TIME_TTL_S = 24 * 3600.0
# The issue asks for "an operator" on first start; that account must also be able to create
# the other accounts, which only role admin may (admin includes every operator right), so it
# is an admin and called that: the name says what it may do.
FIRST_USER = "admin"


def hash_password(password: str) -> str:
    return _HASHER.hash(password)


def verify_password(password_hash: str | None, password: str) -> bool:
    if not password_hash:
        return False
    try:
        return _HASHER.verify(password_hash, password)
    except (VerificationError, InvalidHashError):
        return False


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


class LinkSigner:
    """Short-lived, unguessable tokens for a URL fetched without the session.

    The Rerun web viewer fetches the `.rrd` file it is pointed at by itself, without the
    console's cookie; the backend hands a logged-in viewer a link whose token names the one
    thing it opens (`subject`, e.g. ``replay:<run_id>``) and when it expires, signed with
    HMAC-SHA256 under a key made at start."""

    def __init__(self, key: bytes | None = None) -> None:
        self._key = key if key is not None else secrets.token_bytes(32)

    def sign(self, subject: str, ttl_s: float, now: float | None = None) -> str:
        expires = int((time.time() if now is None else now) + ttl_s)
        return f"{expires}.{self._mac(subject, expires)}"

    def valid(self, subject: str, token: str, now: float | None = None) -> bool:
        expires, _, mac = token.partition(".")
        if not expires.isdigit() or int(expires) < (time.time() if now is None else now):
            return False
        return hmac.compare_digest(mac, self._mac(subject, int(expires)))

    def _mac(self, subject: str, expires: int) -> str:
        return hmac.new(self._key, f"{subject}\n{expires}".encode(), hashlib.sha256).hexdigest()


def new_session(repo: Repo, user: User, settings: Settings) -> str:
    token = secrets.token_urlsafe(32)
    repo.add_session(hash_token(token), user.id, "session", settings.session_ttl_s)
    return token


def authenticate(repo: Repo, username: str, password: str) -> User | None:
    user = repo.user_by_name(username)
    if user is None:
        # Spend the same time as a real check so usernames cannot be probed by timing.
        verify_password(_dummy_hash(), password)
        return None
    return user if verify_password(user.password_hash, password) else None


def issue_one_time_link(repo: Repo, user: User, base_url: str) -> str:
    """A login URL with a fresh one-time token for ``user``: it logs in once, within
    ``ONE_TIME_TTL_S``, and the console's login page then asks for a new password."""
    token = secrets.token_urlsafe(32)
    repo.add_session(hash_token(token), user.id, "one_time", ONE_TIME_TTL_S)
    return f"{base_url.rstrip('/')}/#/login?token={token}"


def bootstrap_first_user(repo: Repo, settings: Settings) -> str | None:
    """With no users: create the account ``admin`` (role admin: operator rights plus user
    management, else nobody could create the other accounts) and return a login URL with a
    one-time token.

    The account has no password until one is set via /api/auth/password; the token works
    once (like Jupyter's startup URL) and expires after ``ONE_TIME_TTL_S``.
    """
    if repo.count_users() > 0:
        return None
    user = repo.add_user(FIRST_USER, Role.admin, None)
    host = "127.0.0.1" if settings.host in ("0.0.0.0", "::") else settings.host
    return issue_one_time_link(repo, user, f"{settings.scheme}://{host}:{settings.port}")


# The line `python -m backend` prints on stdout for the launcher when first_login_handoff is
# set: "FIRST_LOGIN <url>", or "FIRST_LOGIN -" when there are users already (so the launcher
# knows there is nothing to wait for).
FIRST_LOGIN_MARK = "FIRST_LOGIN"


def first_login_handoff_line(url: str | None) -> str:
    return f"{FIRST_LOGIN_MARK} {url or '-'}"


def first_login_banner(url: str) -> str:
    """What the launcher prints last, once everything is ready: the link on the last line."""
    return (f"No users yet: the account {FIRST_USER!r} (role admin: runs benches, edits "
            f"parameters, manages\nusers) has no password. Open the link below to log in and "
            f"set one (it works once, for {ONE_TIME_TTL_S / 3600:g} h),\nthen add operator and "
            f"viewer accounts on the console's Users page.\n"
            f"First login (one-time link, account {FIRST_USER}): {url}")


def first_login_message(url: str) -> str:
    """What the backend prints on first start (its log, stderr), Jupyter style."""
    return (f"no users yet: created the account {FIRST_USER!r} (role admin: runs benches, edits "
            f"parameters and manages users) without a password.\n"
            f"    Open this URL once to log in and set its password (the token works once, "
            f"for {ONE_TIME_TTL_S / 3600:g} h):\n"
            f"        {url}\n"
            f"    Then add operator and viewer accounts on the console's Users page (#/users).")


@functools.cache
def _dummy_hash() -> str:
    return _HASHER.hash(secrets.token_hex(8))
