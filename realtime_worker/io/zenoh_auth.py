"""Zenoh identities: usrpwd credential files, listener dictionaries, the access-control rules
and the mutual-TLS certificates (shared by worker, backend and the site router).

An identity's name says its role, so the access control follows from the dictionary alone:

- ``backend`` or ``backend-<name>``: a backend; it may query ``rpc``/``runs``/``schema`` of
  every bench and subscribe to everything under ``hevbench/``;
- ``worker-<bench>``: the worker of ``<bench>``; it may only publish its own
  ``status|telemetry|events``, hold its own ``alive`` token and answer queries on its own
  ``schema``, ``rpc/**`` and ``runs/**`` keys;
- ``router``: a site router (it listens; its own credentials serve router-to-router links).

Credentials folder (``python -m realtime_worker credentials init --dir DIR ...``), one folder
per identity so each process (or container) is given only its own::

    DIR/<identity>/usrpwd      "user:password" of the identity (0600)
    DIR/<identity>/dictionary  "user:password" lines of who may connect to it when it listens
    DIR/<identity>/ca.pem, cert.pem, key.pem   (``credentials certs``) for tls/ endpoints
    DIR/ca/ca.key, ca.pem                       the CA that signs them (its key stays here)

A backend's dictionary lists the workers and the other backends, a worker's the backends, a
router's every identity. Zenoh's usrpwd dictionary holds plain passwords: a host that runs a
listener holds the passwords of those allowed to connect to it.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import re
import secrets
import subprocess
from pathlib import Path
from typing import Any

from realtime_worker.contract.ids import validate_bench
from realtime_worker.contract.keys import PREFIX, Topic

_IDENTITY_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
USRPWD_FILE = "usrpwd"
DICTIONARY_FILE = "dictionary"
CA_FILE, CERT_FILE, KEY_FILE = "ca.pem", "cert.pem", "key.pem"
ROUTER = "router"
RENEW_DAYS = 30  # ``certs --keep`` renews a certificate that expires sooner


class CredentialsError(ValueError):
    """A credentials file or identity name that cannot be used (names the file or name)."""


def role(identity: str) -> tuple[str, str | None]:
    """("backend", None), ("worker", bench) or ("router", None) for an identity name."""
    if not _IDENTITY_RE.fullmatch(identity):
        raise CredentialsError(f"identity {identity!r}: use letters, digits, '_', '.', '-'")
    if identity == "backend" or identity.startswith("backend-"):
        return "backend", None
    if identity == ROUTER:
        return "router", None
    if identity.startswith("worker-"):
        try:
            return "worker", validate_bench(identity.removeprefix("worker-"))
        except ValueError as exc:
            raise CredentialsError(f"identity {identity!r}: {exc}") from None
    raise CredentialsError(f"identity {identity!r}: name it backend, backend-<name>, "
                           "worker-<bench> or router")


def worker_identity(bench: str) -> str:
    return f"worker-{validate_bench(bench)}"


def _read_pairs(path: Path) -> list[tuple[str, str]]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CredentialsError(f"zenoh credentials {path}: {exc.strerror or exc}") from None
    pairs = []
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        user, sep, password = line.partition(":")
        if not sep or not user or not password:
            raise CredentialsError(f"zenoh credentials {path} line {n}: expected user:password")
        pairs.append((user, password))
    return pairs


def read_credentials(path: Path) -> tuple[str, str]:
    """(user, password) of a ``usrpwd`` file (one ``user:password`` line)."""
    pairs = _read_pairs(path)
    if len(pairs) != 1:
        raise CredentialsError(f"zenoh credentials {path}: expected one user:password line")
    return pairs[0]


def dictionary_users(path: Path) -> list[str]:
    """The user names of a listener dictionary, each checked for a known role."""
    users = [u for u, _ in _read_pairs(path)]
    for u in users:
        role(u)
    return users


# -------------------------------------------------------------------- access control

_DECLARATIONS = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
_ALL_MESSAGES = ["put", "delete", "query", "reply", "declare_queryable", "liveliness_token",
                 *_DECLARATIONS]


def _rule(rid: str, flow: str, messages: list[str], keys: list[str]) -> dict[str, Any]:
    return {"id": rid, "permission": "allow", "flows": [flow], "messages": messages,
            "key_exprs": keys}


def access_control(users: list[str]) -> dict[str, Any]:
    """Zenoh ``access_control`` of a process whose links are all incoming (a router, or a
    backend with no connect endpoints): default deny; rules by username (module doc)."""
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    backends = [u for u in users if role(u)[0] == "backend"]
    if backends:
        everything = [f"{PREFIX}/**"]
        rules += [_rule("backend-in", "ingress", _ALL_MESSAGES, everything),
                  _rule("backend-out", "egress", _ALL_MESSAGES, everything)]
        subjects.append({"id": "backends", "usernames": backends})
        policies.append({"rules": ["backend-in", "backend-out"], "subjects": ["backends"]})
    for user in users:
        kind, bench = role(user)
        if kind != "worker" or bench is None:
            continue
        own = f"{PREFIX}/{bench}"
        served = [f"{own}/{Topic.SCHEMA.value}", f"{own}/rpc/**", f"{own}/runs/**"]
        published = [f"{own}/{t.value}" for t in (Topic.STATUS, Topic.TELEMETRY, Topic.EVENTS)]
        ids = [f"{user}-publish", f"{user}-serve", f"{user}-alive", f"{user}-queries",
               f"{user}-declarations"]
        rules += [_rule(ids[0], "ingress", ["put"], published),
                  _rule(ids[1], "ingress", ["declare_queryable", "reply"], served),
                  _rule(ids[2], "ingress", ["liveliness_token"],
                        [f"{own}/{Topic.ALIVE.value}/*"]),  # one token per boot
                  _rule(ids[3], "egress", ["query"], served),
                  # subscriber and liveliness declarations carry no data: a worker learns
                  # where its own samples go
                  _rule(ids[4], "egress", _DECLARATIONS, [f"{PREFIX}/**"])]
        subjects.append({"id": user, "usernames": [user]})
        policies.append({"rules": ids, "subjects": [user]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


# -------------------------------------------------------------------- credentials folder

def _write_private(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` with mode 0600 from the start, replacing it atomically."""
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    os.chmod(tmp, 0o600)
    os.replace(tmp, path)


def _may_connect(listener: str, user: str) -> bool:
    kind = role(listener)[0]
    if kind == "router":
        return True
    if kind == "backend":
        return role(user)[0] in ("worker", "backend", "router")
    return role(user)[0] == "backend"  # a worker's listen port serves backends only


def identities(folder: Path) -> list[str]:
    """The identities that have a ``usrpwd`` file in ``folder``, sorted."""
    if not folder.is_dir():
        return []
    return sorted(p.parent.name for p in folder.glob(f"*/{USRPWD_FILE}"))


def _write_dictionaries(folder: Path) -> None:
    names = identities(folder)
    creds = {n: read_credentials(folder / n / USRPWD_FILE) for n in names}
    for n in names:
        lines = [f"{u}:{p}\n" for u, p in (creds[m] for m in names) if _may_connect(n, u)]
        _write_private(folder / n / DICTIONARY_FILE, "".join(lines))


def init_credentials(folder: Path, names: list[str]) -> list[str]:
    """Create the credentials of the ``names`` that have none yet (a first start) and rewrite
    every dictionary; returns the identities created. Existing passwords are kept."""
    created = []
    for n in names:
        role(n)
        if not (folder / n / USRPWD_FILE).exists():
            _write_private(folder / n / USRPWD_FILE, f"{n}:{secrets.token_urlsafe(32)}\n")
            created.append(n)
    _write_dictionaries(folder)
    return created


def rotate_credentials(folder: Path, names: list[str] | None = None) -> list[str]:
    """New passwords for ``names`` (all identities when None), dictionaries rewritten; the
    processes read them when they (re)open their zenoh session."""
    known = identities(folder)
    chosen = known if names is None else names
    for n in chosen:
        if n not in known:
            raise CredentialsError(f"identity {n!r} has no credentials in {folder}; "
                                   "create it with `credentials init`")
        _write_private(folder / n / USRPWD_FILE, f"{n}:{secrets.token_urlsafe(32)}\n")
    _write_dictionaries(folder)
    return chosen


def _openssl(*args: str) -> None:
    proc = subprocess.run(["openssl", *args], capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise CredentialsError(f"openssl {args[0]} failed: {proc.stderr.strip()[-300:]}")


def _is_ip(host: str) -> bool:
    try:
        ipaddress.ip_address(host)
    except ValueError:
        return False
    return True


def certificate_current(folder: Path, name: str, hosts: list[str]) -> bool:
    """Identity ``name`` in ``folder`` has a certificate signed by the folder's CA, going with
    its key, naming exactly ``hosts`` and valid for ``RENEW_DAYS`` more days."""
    from cryptography import x509
    from cryptography.exceptions import InvalidSignature
    from cryptography.hazmat.primitives.serialization import load_pem_private_key

    out = folder / name
    try:
        cert = x509.load_pem_x509_certificate((out / CERT_FILE).read_bytes())
        ca = x509.load_pem_x509_certificate((folder / "ca" / CA_FILE).read_bytes())
        cert.verify_directly_issued_by(ca)
        key = load_pem_private_key((out / KEY_FILE).read_bytes(), password=None)
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except (OSError, ValueError, TypeError, InvalidSignature, x509.ExtensionNotFound):
        return False
    named = set(san.get_values_for_type(x509.DNSName)) | {
        str(a) for a in san.get_values_for_type(x509.IPAddress)}
    wanted = {str(ipaddress.ip_address(h)) if _is_ip(h) else h for h in hosts}
    left = cert.not_valid_after_utc - datetime.datetime.now(datetime.UTC)
    return (key.public_key() == cert.public_key() and named == wanted
            and left > datetime.timedelta(days=RENEW_DAYS))


def make_certificates(folder: Path, name: str, hosts: list[str], days: int = 825) -> Path:
    """A CA in ``folder/ca`` (made once) and, for identity ``name``, ``cert.pem``/``key.pem``
    signed by it (CN = name, subjectAltName = ``hosts``: DNS names or IP addresses the others
    connect to) plus a copy of ``ca.pem``, in ``folder/name``; every file 0600. Needs the
    ``openssl`` command."""
    role(name)
    ca_dir = folder / "ca"
    ca_key, ca_pem = ca_dir / "ca.key", ca_dir / CA_FILE
    if not ca_pem.exists():
        ca_dir.mkdir(mode=0o700, parents=True, exist_ok=True)
        _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256",
                 "-nodes", "-keyout", str(ca_key), "-out", str(ca_pem), "-days", "3650",
                 "-subj", "/CN=hevbench zenoh CA")
        os.chmod(ca_key, 0o600)
        os.chmod(ca_pem, 0o600)
    out = folder / name
    out.mkdir(mode=0o700, parents=True, exist_ok=True)
    san = ",".join(("IP:" if _is_ip(h) else "DNS:") + h for h in hosts)
    ext = out / "cert.ext"
    ext.write_text(f"subjectAltName={san}\nextendedKeyUsage=serverAuth,clientAuth\n"
                   "basicConstraints=CA:FALSE\n")
    csr = out / "cert.csr"
    try:
        _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes",
                 "-keyout", str(out / KEY_FILE), "-out", str(csr), "-subj", f"/CN={name}")
        os.chmod(out / KEY_FILE, 0o600)
        _openssl("x509", "-req", "-in", str(csr), "-CA", str(ca_pem), "-CAkey", str(ca_key),
                 "-CAcreateserial", "-out", str(out / CERT_FILE), "-days", str(days),
                 "-extfile", str(ext))
    finally:
        csr.unlink(missing_ok=True)
        ext.unlink(missing_ok=True)
    for f in (out / CERT_FILE, ca_dir / "ca.srl"):
        os.chmod(f, 0o600)
    _write_private(out / CA_FILE, ca_pem.read_text(encoding="utf-8"))
    return out


def identity_settings(folder: Path) -> dict[str, Any]:
    """``ZenohSettings`` fields for one identity's folder: its credentials, its dictionary
    (when present) and its TLS files (when ``cert.pem`` is present)."""
    if not (folder / USRPWD_FILE).is_file():
        raise CredentialsError(f"zenoh identity {folder}: no {USRPWD_FILE} file "
                               "(create it with `python -m realtime_worker credentials init`)")
    out: dict[str, Any] = {"credentials": folder / USRPWD_FILE}
    if (folder / DICTIONARY_FILE).is_file():
        out["dictionary"] = folder / DICTIONARY_FILE
    if (folder / CERT_FILE).is_file():
        out["tls"] = {"root_ca": folder / CA_FILE, "certificate": folder / CERT_FILE,
                      "private_key": folder / KEY_FILE}
    return out
