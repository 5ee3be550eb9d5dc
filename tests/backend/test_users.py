"""User management routes (admin): list, add, change role, disable / re-enable, reset a
password, and the rules around them, against the real app and SQLite."""

from __future__ import annotations

from typing import Any

import pytest

from tests.backend.conftest import Backend

pytestmark = pytest.mark.timeout(60)

PW = "secret-pass"


def _login(b: Backend, name: str, password: str = PW) -> Any:
    r = b.client.post("/api/auth/login", json={"username": name, "password": password})
    b.client.cookies.clear()
    return r


def _bearer(r: Any) -> dict[str, str]:
    assert r.status_code == 200, r.text
    return {"Authorization": f"Bearer {r.json()['token']}"}


def _me(b: Backend, headers: dict[str, str]) -> int:
    return int(b.client.get("/api/auth/me", headers=headers).status_code)


def _patch(b: Backend, name: str, headers: dict[str, str] | None = None, **body: Any) -> Any:
    return b.client.patch(f"/api/auth/users/{name}", headers=headers or b.admin, json=body)


def test_list_users(backend: Backend) -> None:
    r = backend.client.get("/api/auth/users", headers=backend.admin)
    assert r.status_code == 200, r.text
    users = {u["username"]: u for u in r.json()}
    assert set(users) == {"admin", "olga", "otto", "vera"}
    assert users["vera"]["role"] == "viewer" and users["vera"]["disabled"] is False
    assert users["vera"]["password_set"] is True and users["vera"]["created_at"] > 0
    # the first admin logged in with its one-time link and has not set a password
    assert users["admin"]["password_set"] is False


def test_add_user_and_duplicate(backend: Backend) -> None:
    r = backend.client.post("/api/auth/users", headers=backend.admin,
                            json={"username": "nina", "password": PW, "role": "operator"})
    assert r.status_code == 201, r.text
    assert r.json()["username"] == "nina" and r.json()["role"] == "operator"
    assert _login(backend, "nina").status_code == 200
    r = backend.client.post("/api/auth/users", headers=backend.admin,
                            json={"username": "nina", "password": PW, "role": "viewer"})
    assert r.status_code == 409 and "'nina' exists" in r.json()["detail"]


def test_operators_and_viewers_get_403_anonymous_401(backend: Backend) -> None:
    c = backend.client
    calls: list[tuple[str, str, Any]] = [
        ("get", "/api/auth/users", None),
        ("post", "/api/auth/users", {"username": "eve", "password": PW, "role": "admin"}),
        ("patch", "/api/auth/users/vera", {"role": "admin"}),
        ("patch", "/api/auth/users/vera", {"disabled": True}),
        ("post", "/api/auth/users/vera/password", {"new_password": "another-pass"}),
        ("post", "/api/auth/users/vera/password", {}),
    ]
    for method, url, body in calls:
        kw = {"json": body} if body is not None else {}
        for who in (backend.operator, backend.viewer):
            r = c.request(method, url, headers=who, **kw)
            assert r.status_code == 403, (method, url, r.status_code, r.text)
            assert "needs admin" in r.json()["detail"]
        assert c.request(method, url, **kw).status_code == 401, (method, url)
    # nothing changed
    assert _login(backend, "vera").status_code == 200
    users = {u["username"]: u for u in c.get("/api/auth/users", headers=backend.admin).json()}
    assert "eve" not in users and users["vera"]["role"] == "viewer"


def test_disable_ends_sessions_and_refuses_login_until_enabled(backend: Backend) -> None:
    otto = backend.operator
    assert _me(backend, otto) == 200
    r = _patch(backend, "otto", disabled=True)
    assert r.status_code == 200, r.text
    assert r.json()["disabled"] is True
    assert _me(backend, otto) == 401  # the open session ended at once
    r = _login(backend, "otto")
    assert r.status_code == 403 and "'otto' is disabled" in r.json()["detail"]
    # a wrong password still says only that (no hint whether the account exists)
    r = _login(backend, "otto", "wrong-pass")
    assert r.status_code == 401 and r.json()["detail"] == "wrong username or password"
    r = _patch(backend, "otto", disabled=False)
    assert r.status_code == 200 and r.json()["disabled"] is False
    assert _me(backend, _bearer(_login(backend, "otto"))) == 200
    assert _me(backend, otto) == 401  # the old session stays ended


def test_disable_closes_an_open_live_socket(backend: Backend) -> None:
    from starlette.websockets import WebSocketDisconnect

    backend.start_worker("b1")  # frames keep coming: the socket would stay open
    with backend.client.websocket_connect("/api/benches/b1/live", headers=backend.operator) as ws:
        assert ws.receive_json()["type"] == "frame"
        assert _patch(backend, "otto", disabled=True).status_code == 200
        with pytest.raises(WebSocketDisconnect) as err:
            while True:  # the test's timeout bounds this
                ws.receive_json()
    assert err.value.code == 4401


def test_disable_ends_a_pending_one_time_link(backend: Backend) -> None:
    r = backend.client.post("/api/auth/users/otto/password", headers=backend.admin, json={})
    token = r.json()["login_url"].split("token=", 1)[1]
    assert _patch(backend, "otto", disabled=True).status_code == 200
    assert _patch(backend, "otto", disabled=False).status_code == 200
    r = backend.client.get("/api/auth/token", params={"token": token})
    assert r.status_code == 401, r.text


def test_change_role_takes_effect_on_the_next_request(backend: Backend) -> None:
    vera = backend.viewer
    assert backend.client.post("/api/benches/b1/lock", headers=vera).status_code == 403
    r = _patch(backend, "vera", role="operator")
    assert r.status_code == 200 and r.json()["role"] == "operator"
    assert backend.client.get("/api/auth/me", headers=vera).json()["role"] == "operator"
    r = _patch(backend, "vera", role="admin")
    assert r.status_code == 200
    assert backend.client.get("/api/auth/users", headers=vera).status_code == 200
    r = _patch(backend, "vera", role="viewer")
    assert r.status_code == 200
    assert backend.client.get("/api/auth/users", headers=vera).status_code == 403


def test_admin_cannot_disable_or_demote_themselves(backend: Backend) -> None:
    # a second admin exists, so only the self rule applies
    assert _patch(backend, "olga", role="admin").status_code == 200
    r = _patch(backend, "admin", disabled=True)
    assert r.status_code == 409 and "your own account" in r.json()["detail"]
    r = _patch(backend, "admin", role="operator")
    assert r.status_code == 409 and "your own account" in r.json()["detail"]
    r = _patch(backend, "admin", role="viewer", disabled=True)
    assert r.status_code == 409
    r = backend.client.post("/api/auth/users/admin/password", headers=backend.admin, json={})
    assert r.status_code == 409 and "POST /api/auth/password" in r.json()["detail"]
    me = backend.client.get("/api/auth/me", headers=backend.admin).json()
    assert me == {"username": "admin", "role": "admin"}
    # the same for the other admin: allowed (admin is not the last one)
    assert _patch(backend, "olga", role="operator").status_code == 200


def test_a_second_admin_may_demote_the_first(backend: Backend) -> None:
    assert _patch(backend, "olga", role="admin").status_code == 200
    olga = backend.operator2
    r = _patch(backend, "admin", olga, role="operator")
    assert r.status_code == 200 and r.json()["role"] == "operator"
    # admin is an operator now: user management is refused at once
    assert _patch(backend, "olga", role="operator").status_code == 403
    r = _patch(backend, "olga", olga, role="operator")
    assert r.status_code == 409 and "your own account" in r.json()["detail"]


def test_last_admin_rule_in_the_repository(backend: Backend) -> None:
    """The self rule makes the last-admin case unreachable over HTTP for a single admin;
    the repository refuses it as well (two admins demoting each other at once)."""
    from backend.repos import LastAdminError, Role

    repo = backend.client.app.state.services.repo
    admin = repo.user_by_name("admin")
    with pytest.raises(LastAdminError):
        repo.set_role(admin.id, Role.operator)
    with pytest.raises(LastAdminError):
        repo.set_disabled(admin.id, True)
    assert repo.user_by_name("admin").role is Role.admin
    assert not repo.user_by_name("admin").disabled


def test_last_admin_over_http_with_auth_disabled(tmp_path: Any) -> None:
    """With auth disabled (loopback) the anonymous admin is nobody's account, so the
    last-admin rule is what protects the only admin."""
    from fastapi.testclient import TestClient

    from backend.app import create_app
    from tests.backend.conftest import make_settings
    from tests.helpers import free_port

    settings = make_settings(tmp_path, free_port(), host="127.0.0.1", auth_disabled=True)
    # with auth disabled, state changes must name a loopback Host
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as c:
        r = c.patch("/api/auth/users/admin", json={"role": "operator"})
        assert r.status_code == 409, r.text
        assert "'admin'" in r.json()["detail"] and "last enabled admin" in r.json()["detail"]
        r = c.patch("/api/auth/users/admin", json={"disabled": True})
        assert r.status_code == 409 and "last enabled admin" in r.json()["detail"]


def test_reset_password_with_a_new_password(backend: Backend) -> None:
    otto = backend.operator
    r = backend.client.post("/api/auth/users/otto/password", headers=backend.admin,
                            json={"new_password": "fresh-pass-2"})
    assert r.status_code == 200, r.text
    assert r.json()["login_url"] is None and "sessions ended" in r.json()["message"]
    assert _me(backend, otto) == 401
    assert _login(backend, "otto").status_code == 401
    assert _login(backend, "otto", "fresh-pass-2").status_code == 200


def test_reset_password_hands_out_a_one_time_link(backend: Backend) -> None:
    otto = backend.operator
    r = backend.client.post("/api/auth/users/otto/password", headers=backend.admin)  # no body
    assert r.status_code == 200, r.text
    url = r.json()["login_url"]
    assert url.startswith("http://testserver/#/login?token="), url
    assert _me(backend, otto) == 401
    assert _login(backend, "otto").status_code == 401  # the old password is gone
    users = {u["username"]: u for u in
             backend.client.get("/api/auth/users", headers=backend.admin).json()}
    assert users["otto"]["password_set"] is False
    token = url.split("token=", 1)[1]
    new = _bearer(backend.client.get("/api/auth/token", params={"token": token}))
    backend.client.cookies.clear()
    assert backend.client.get("/api/auth/me", headers=new).json()["username"] == "otto"
    assert backend.client.post("/api/auth/password", headers=new,
                               json={"new_password": "otto-new-pass"}).status_code == 200
    assert _login(backend, "otto", "otto-new-pass").status_code == 200
    # works once
    assert backend.client.get("/api/auth/token", params={"token": token}).status_code == 401


def test_reset_link_refused_for_a_disabled_account(backend: Backend) -> None:
    assert _patch(backend, "otto", disabled=True).status_code == 200
    r = backend.client.post("/api/auth/users/otto/password", headers=backend.admin, json={})
    assert r.status_code == 409 and "disabled: enable it first" in r.json()["detail"]


def test_bad_input_names_the_problem(backend: Backend) -> None:
    c, admin = backend.client, backend.admin
    r = c.patch("/api/auth/users/nobody", headers=admin, json={"role": "viewer"})
    assert r.status_code == 404 and r.json()["detail"] == "no user 'nobody'"
    r = c.post("/api/auth/users/nobody/password", headers=admin, json={})
    assert r.status_code == 404 and "'nobody'" in r.json()["detail"]
    r = c.patch("/api/auth/users/vera", headers=admin, json={})
    assert r.status_code == 422 and "give role and/or disabled" in r.text
    r = c.patch("/api/auth/users/vera", headers=admin, json={"role": "boss"})
    assert r.status_code == 422 and "role" in r.text
    r = c.patch("/api/auth/users/vera", headers=admin, json={"colour": "red"})
    assert r.status_code == 422 and "colour" in r.text
    r = c.post("/api/auth/users/vera/password", headers=admin, json={"new_password": "short"})
    assert r.status_code == 422 and "new_password" in r.text


def test_first_login_pending_only_until_an_admin_has_a_password(backend: Backend) -> None:
    c = backend.client
    # the fixture used the first-start link already: nothing pending
    assert c.get("/api/auth/first-login").json() == {"pending": False}


def test_first_login_pending_on_a_fresh_database(tmp_path: Any) -> None:
    from fastapi.testclient import TestClient

    from backend.app import create_app
    from tests.backend.conftest import make_settings
    from tests.helpers import free_port

    with TestClient(create_app(make_settings(tmp_path, free_port()))) as c:
        assert c.get("/api/auth/first-login").json() == {"pending": True}
        token = c.app.state.services.first_login_url.split("token=", 1)[1]
        r = c.get("/api/auth/token", params={"token": token})
        c.cookies.clear()
        # link used, no password yet: nothing pending (the token works once)
        assert c.get("/api/auth/first-login").json() == {"pending": False}
        admin = _bearer(r)
        r = c.post("/api/auth/users", headers=admin,
                   json={"username": "otto", "password": PW, "role": "operator"})
        assert r.status_code == 201
        # an operator's reset link is no first login
        assert c.post("/api/auth/users/otto/password", headers=admin, json={}).status_code == 200
        assert c.get("/api/auth/first-login").json() == {"pending": False}
