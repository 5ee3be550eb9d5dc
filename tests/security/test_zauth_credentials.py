"""The credentials command and the access-control rules it implies: files made at first start
with mode 0600 and kept on the next start, rotation, identity names checked, certificates for
mutual TLS (made once with ``--keep``), and the zenoh settings that refuse plain tcp/ off
loopback."""

from __future__ import annotations

import re
import stat
import subprocess
import sys
from pathlib import Path

import pydantic
import pytest

from realtime_worker.io import zenoh_auth
from realtime_worker.io.zenoh_config import ZenohSettings, build_config

REPO = Path(__file__).resolve().parents[2]


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "realtime_worker", "credentials", *args],
                          capture_output=True, text=True, timeout=60, cwd=REPO,
                          env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})


def test_init_keeps_passwords_rotate_changes_them_files_0600(tmp_path: Path) -> None:
    d = tmp_path / "creds"
    r = _cli("init", "--dir", str(d), "--backend", "backend", "--bench", "cell1", "--router")
    assert r.returncode == 0, r.stderr
    assert zenoh_auth.identities(d) == ["backend", "router", "worker-cell1"]
    files = [p for p in d.rglob("*") if p.is_file()]
    assert files and all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in files)
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o700 for p in d.iterdir())
    first = {n: zenoh_auth.read_credentials(d / n / "usrpwd") for n in zenoh_auth.identities(d)}
    assert _cli("init", "--dir", str(d), "--bench", "cell2").returncode == 0
    again = {n: zenoh_auth.read_credentials(d / n / "usrpwd") for n in first}
    assert again == first  # a second start keeps them
    users = {n: zenoh_auth.dictionary_users(d / n / "dictionary")
             for n in zenoh_auth.identities(d)}
    assert sorted(users["router"]) == ["backend", "router", "worker-cell1", "worker-cell2"]
    assert users["worker-cell1"] == ["backend"]
    assert sorted(users["backend"]) == ["backend", "router", "worker-cell1", "worker-cell2"]
    assert _cli("rotate", "--dir", str(d), "--identity", "worker-cell1").returncode == 0
    rotated = zenoh_auth.read_credentials(d / "worker-cell1" / "usrpwd")
    assert rotated[0] == "worker-cell1" and rotated != first["worker-cell1"]
    assert f"worker-cell1:{rotated[1]}" in (d / "router" / "dictionary").read_text()
    assert zenoh_auth.read_credentials(d / "backend" / "usrpwd") == first["backend"]
    bad = _cli("rotate", "--dir", str(d), "--identity", "worker-nope")
    assert bad.returncode == 2 and "no credentials" in bad.stderr
    bad = _cli("init", "--dir", str(d), "--backend", "operator1")
    assert bad.returncode == 2 and "backend-<name>" in bad.stderr


def test_certificates_for_mutual_tls(tmp_path: Path) -> None:
    r = _cli("certs", "--dir", str(tmp_path), "--name", "worker-cell1", "--host", "cell1-pc",
             "--host", "10.77.0.2")
    assert r.returncode == 0, r.stderr
    out = subprocess.run(["openssl", "x509", "-in", str(tmp_path / "worker-cell1/cert.pem"),
                          "-noout", "-subject", "-ext", "subjectAltName"],
                         capture_output=True, text=True, check=True).stdout
    assert "CN = worker-cell1" in out and "DNS:cell1-pc" in out and "IP Address:10.77.0.2" in out
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert {p.name for p in files} == {"ca.key", "ca.pem", "ca.srl", "cert.pem", "key.pem"}
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in files)


def test_certs_keep_makes_once_and_renews_when_hosts_or_ca_change(tmp_path: Path) -> None:
    """``certs --keep`` (docker-compose.yml's one-shot): a current certificate is kept; one for
    other hosts, or signed by a CA that was replaced, is made again."""
    def certs(*hosts: str) -> str:
        args = [a for h in hosts for a in ("--host", h)]
        r = _cli("certs", "--keep", "--dir", str(tmp_path), "--name", "router", *args)
        assert r.returncode == 0, r.stderr
        return r.stdout

    def cert() -> bytes:
        return (tmp_path / "router" / "cert.pem").read_bytes()

    assert "in " in certs("zenoh", "127.0.0.1")
    first = cert()
    assert "kept" in certs("127.0.0.1", "zenoh") and cert() == first  # same set of hosts
    assert "kept" not in certs("zenoh") and cert() != first
    second = cert()
    for f in (tmp_path / "ca").iterdir():  # a new CA: every certificate is made again
        f.unlink()
    assert "kept" not in certs("zenoh") and cert() != second
    ca = (tmp_path / "ca" / "ca.pem").read_bytes()
    assert (tmp_path / "router" / "ca.pem").read_bytes() == ca
    assert zenoh_auth.certificate_current(tmp_path, "router", ["zenoh"])
    (tmp_path / "router" / "key.pem").write_text("not a key\n")
    assert not zenoh_auth.certificate_current(tmp_path, "router", ["zenoh"])


def test_tcp_off_loopback_is_refused_tls_needs_mutual(tmp_path: Path) -> None:
    """Every endpoint off loopback, connect or listen, is tls/ with mutual TLS; a usrpwd
    dictionary alone no longer admits a tcp/ listener there. The unspecified address (every
    interface) and host names (a compose service name too) are off loopback."""
    d = tmp_path / "creds"
    zenoh_auth.init_credentials(d, ["backend", "worker-cell1"])
    zenoh_auth.make_certificates(d, "backend", ["127.0.0.1"])
    ident = zenoh_auth.identity_settings(d / "backend")
    no_tls = {k: v for k, v in ident.items() if k != "tls"}
    for ep in ("tcp/0.0.0.0:7447", "tcp/[::]:7447", "tcp/10.77.0.1:7447",
               "tcp/backend.site:7447", "tcp/zenoh:7447"):
        for fields in ({"listen": (ep,), **no_tls}, {"listen": (ep,), **ident}):
            with pytest.raises(pydantic.ValidationError,
                               match=f"listen endpoint '{re.escape(ep)}' is off loopback.*"
                                     "credentials certs"):
                ZenohSettings(**fields)
        if "0.0.0.0" not in ep and "::" not in ep:
            with pytest.raises(pydantic.ValidationError, match=f"connect endpoint "
                               f"'{re.escape(ep)}' is off loopback.*must be tls/"):
                ZenohSettings(mode="client", connect=(ep,), **ident)
        tls_ep = "tls/" + ep.removeprefix("tcp/")
        ZenohSettings(listen=(tls_ep,), **ident)  # mutual TLS: accepted
        with pytest.raises(pydantic.ValidationError, match="it needs mutual TLS"):
            ZenohSettings(listen=(tls_ep,),
                          **{**ident, "tls": {**ident["tls"], "mutual": False}})
    ZenohSettings(mode="client", connect=("tls/router.site:7447",), **ident)
    for ep in ("tcp/127.0.0.1:7447", "tcp/localhost:7447", "tcp/[::1]:7447", "tcp/127.0.0.2:1"):
        ZenohSettings(listen=(ep,), connect=(ep,))  # loopback: tcp/ is fine
    # the access control is applied where every link comes in, not on a process that connects
    assert ZenohSettings(listen=("tls/0.0.0.0:1",), **ident).applies_access_control
    assert not ZenohSettings(listen=("tcp/127.0.0.1:1",), connect=("tcp/127.0.0.1:2",),
                             **ident).applies_access_control
    cfg = build_config(ZenohSettings(listen=("tcp/127.0.0.1:1",), **ident))
    assert '"default_permission":"deny"' in cfg.get_json("access_control").replace(" ", "")
    (d / "backend/usrpwd").write_text("no colon here\n")
    with pytest.raises(zenoh_auth.CredentialsError, match="expected user:password"):
        build_config(ZenohSettings(listen=("tcp/127.0.0.1:1",), **ident))


def test_access_control_rules_by_role() -> None:
    acl = zenoh_auth.access_control(["backend", "worker-cell1", "router"])
    rules = {r["id"]: r for r in acl["rules"]}
    assert acl["default_permission"] == "deny"
    assert rules["worker-cell1-publish"]["key_exprs"] == [
        "hevbench/cell1/status", "hevbench/cell1/telemetry", "hevbench/cell1/events"]
    assert all("query" not in r["messages"] for i, r in rules.items()
               if i.startswith("worker-") and "ingress" in r["flows"])
    assert [s["usernames"] for s in acl["subjects"]] == [["backend"], ["worker-cell1"]]
    with pytest.raises(zenoh_auth.CredentialsError, match="worker-<bench>"):
        zenoh_auth.access_control(["operator1"])
