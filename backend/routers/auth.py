"""/api/auth: password login, one-time token login, logout, me, password; user management
(admin): list, add, change role, disable / re-enable, reset a password.

Rules: a disabled user's sessions and links end at once and they cannot log in; an admin
cannot disable, demote, reset or log out themselves through these routes, and the last enabled
admin stays one (409 naming the problem); a reset ends the user's sessions. Changing one's own
password needs the current one (unless the account has none: a one-time link) and ends the
user's other sessions. Failed logins and wrong current passwords are throttled per account
and per client address (429 with Retry-After), and password hashing runs a bounded number at
a time (503 with Retry-After when the queue is full): `backend/login_guard.py`.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from fastapi import APIRouter, HTTPException, Request, Response, status

from backend.deps import COOKIE, Admin, ServicesDep, UserDep, request_token
from backend.login_guard import HashBusy
from backend.repos import LastAdminError, User
from backend.schemas import (
    FirstLogin,
    LoginIn,
    LoginOut,
    Me,
    Message,
    PasswordIn,
    PasswordResetIn,
    PasswordResetOut,
    UserIn,
    UserOut,
    UserPatch,
)
from backend.security import (
    ONE_TIME_TTL_S,
    authenticate,
    hash_password,
    hash_token,
    issue_one_time_link,
    new_session,
    verify_password,
)

router = APIRouter(prefix="/api/auth", tags=["auth"])


def _issue(svc: ServicesDep, user: User, response: Response) -> LoginOut:
    token = new_session(svc.repo, user, svc.settings)
    response.set_cookie(COOKIE, token, httponly=True, samesite="strict",
                        secure=svc.settings.secure_cookie,
                        max_age=int(svc.settings.session_ttl_s))
    return LoginOut(token=token, username=user.username, role=user.role)


def _client(request: Request) -> str:
    return request.client.host if request.client else "unknown"


def _throttle(svc: ServicesDep, account: str, client: str) -> None:
    wait = svc.login.retry_after_s(account, client)
    if wait:
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS,
                            f"too many failed logins for {account!r} or from {client}: try "
                            f"again in {wait} s", headers={"Retry-After": str(wait)})


@contextmanager
def _hashing(svc: ServicesDep) -> Iterator[None]:
    """One of the few password-hashing slots, or 503."""
    try:
        with svc.login.hashing.slot():
            yield
    except HashBusy as exc:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, f"{exc}: try again",
                            headers={"Retry-After": "1"}) from None


def _hash(svc: ServicesDep, password: str) -> str:
    with _hashing(svc):
        return hash_password(password)


@router.post("/login", response_model=LoginOut, responses={
    429: {"description": "too many failed logins for the account or from the client"},
    503: {"description": "too many password checks queued"}})
def login(body: LoginIn, request: Request, svc: ServicesDep, response: Response) -> LoginOut:
    client = _client(request)
    _throttle(svc, body.username, client)
    with _hashing(svc):
        user = authenticate(svc.repo, body.username, body.password)
    if user is None:
        svc.login.failed(body.username, client)
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong username or password")
    svc.login.succeeded(body.username)
    if user.disabled:
        raise HTTPException(status.HTTP_403_FORBIDDEN,
                            f"account {user.username!r} is disabled: ask an admin to enable it")
    return _issue(svc, user, response)


@router.get("/token", response_model=LoginOut)
def token_login(token: str, svc: ServicesDep, response: Response) -> LoginOut:
    """The one-time URL printed at first start: exchanges the token for a session, once."""
    user = svc.repo.consume_one_time(hash_token(token))
    if user is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED,
                            "one-time token unknown, expired or already used (or its account "
                            "is disabled)")
    return _issue(svc, user, response)


@router.post("/logout", response_model=Message)
def logout(request: Request, user: UserDep, svc: ServicesDep, response: Response) -> Message:
    auth = request.headers.get("authorization", "")
    token = auth[7:].strip() if auth.lower().startswith("bearer ") else \
        request.cookies.get(COOKIE)
    if token:
        svc.repo.delete_session(hash_token(token))
    response.delete_cookie(COOKIE)
    return Message(message=f"{user.username} logged out")


@router.get("/me", response_model=Me)
def me(user: UserDep) -> Me:
    return Me(username=user.username, role=user.role)


@router.post("/password", response_model=Message)
def set_password(body: PasswordIn, request: Request, user: UserDep, svc: ServicesDep) -> Message:
    """Needs ``current_password`` when the account has one; ends the user's other sessions."""
    if user.password_hash is not None:
        if body.current_password is None:
            raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                                "current_password: give your current password to set a new one")
        client = _client(request)
        _throttle(svc, user.username, client)
        with _hashing(svc):
            right = verify_password(user.password_hash, body.current_password)
        if not right:
            svc.login.failed(user.username, client)
            raise HTTPException(status.HTTP_403_FORBIDDEN, "current_password is wrong")
    svc.repo.set_password(user.id, _hash(svc, body.new_password))
    token = request_token(request)
    ended = svc.repo.end_sessions(user.id, keep=hash_token(token) if token else None)
    return Message(message=f"password set; {ended} other session(s) ended")


@router.get("/first-login", response_model=FirstLogin)
def first_login(svc: ServicesDep) -> FirstLogin:
    """Public: whether the login page offers the one-time token form (first start only)."""
    return FirstLogin(pending=svc.repo.first_login_pending())


def _out(user: User) -> UserOut:
    return UserOut(username=user.username, role=user.role, disabled=user.disabled,
                   password_set=user.password_hash is not None, created_at=user.created_at)


def _target(svc: ServicesDep, username: str) -> User:
    user = svc.repo.user_by_name(username)
    if user is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no user {username!r}")
    return user


def _not_self(admin: User, user: User, what: str) -> None:
    if admin.id == user.id:
        raise HTTPException(status.HTTP_409_CONFLICT,
                            f"you cannot {what} your own account; another admin can")


def _last_admin(user: User, what: str) -> HTTPException:
    return HTTPException(status.HTTP_409_CONFLICT,
                         f"cannot {what} {user.username!r}: it is the last enabled admin "
                         "(make another user admin first)")


@router.get("/users", response_model=list[UserOut])
def list_users(_: Admin, svc: ServicesDep) -> list[UserOut]:
    return [_out(u) for u in svc.repo.list_users()]


@router.post("/users", response_model=UserOut, status_code=status.HTTP_201_CREATED)
def add_user(body: UserIn, _: Admin, svc: ServicesDep) -> UserOut:
    if svc.repo.user_by_name(body.username) is not None:
        raise HTTPException(status.HTTP_409_CONFLICT, f"user {body.username!r} exists")
    return _out(svc.repo.add_user(body.username, body.role, _hash(svc, body.password)))


@router.patch("/users/{username}", response_model=UserOut)
def change_user(username: str, body: UserPatch, admin: Admin, svc: ServicesDep) -> UserOut:
    """Change the role (effective on the user's next request) and/or disable (sessions end
    at once) or re-enable the account."""
    user = _target(svc, username)
    new_role = body.role if body.role is not None and body.role != user.role else None
    disable = body.disabled if body.disabled is not None and body.disabled != user.disabled \
        else None
    if new_role is not None:
        _not_self(admin, user, "change the role of")
    if disable:
        _not_self(admin, user, "disable")
    if new_role is not None:
        try:
            svc.repo.set_role(user.id, new_role)
        except LastAdminError:
            raise _last_admin(user, f"make {new_role.value} out of") from None
    if disable is not None:
        try:
            svc.repo.set_disabled(user.id, disable)
        except LastAdminError:
            raise _last_admin(user, "disable") from None
    return _out(_target(svc, username))


@router.post("/users/{username}/password", response_model=PasswordResetOut)
def reset_password(username: str, request: Request, admin: Admin, svc: ServicesDep,
                   body: PasswordResetIn | None = None) -> PasswordResetOut:
    """Ends the user's sessions; sets ``new_password``, or without one (or without a body)
    removes the password and answers a one-time set-password link (the first-login kind)."""
    new_password = body.new_password if body is not None else None
    user = _target(svc, username)
    if admin.id == user.id:
        raise HTTPException(status.HTTP_409_CONFLICT,
                            "this resets another user's password; set your own with "
                            "POST /api/auth/password")
    if new_password is None and user.disabled:
        raise HTTPException(status.HTTP_409_CONFLICT,
                            f"account {username!r} is disabled: enable it first, a one-time "
                            "link would not work")
    svc.repo.end_sessions(user.id)
    if new_password is not None:
        svc.repo.set_password(user.id, _hash(svc, new_password))
        return PasswordResetOut(username=username,
                                message=f"password of {username!r} set; sessions ended")
    svc.repo.set_password(user.id, None)
    url = issue_one_time_link(svc.repo, user, str(request.base_url))
    return PasswordResetOut(username=username, login_url=url,
                            message=f"password of {username!r} removed, sessions ended: "
                                    "the link lets them set a new one (once, within "
                                    f"{ONE_TIME_TTL_S / 3600:g} h)")


@router.delete("/users/{username}/sessions", response_model=Message)
def end_user_sessions(username: str, admin: Admin, svc: ServicesDep) -> Message:
    """Log the user out everywhere (sessions and unused one-time links); the account stays
    enabled and its password unchanged."""
    user = _target(svc, username)
    _not_self(admin, user, "end the sessions of")
    ended = svc.repo.end_sessions(user.id)
    return Message(message=f"{ended} session(s) of {username!r} ended")
