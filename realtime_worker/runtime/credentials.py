"""``python -m realtime_worker credentials init|rotate|certs|acl --dir DIR``: zenoh identities.

Boundary: command line only; the files and rules are ``realtime_worker.io.zenoh_auth``.

- ``init --backend backend --bench virtual [--router]`` creates the usrpwd credentials of the
  identities that have none yet (a first start: existing passwords are kept) and rewrites
  every identity's listener dictionary;
- ``rotate [--identity NAME ...]`` gives new passwords (all identities by default); restart
  the processes so they reopen their zenoh sessions with them;
- ``certs --name NAME --host HOST ... [--keep]`` makes the CA (once) and NAME's mutual-TLS
  certificate for the host names / addresses the others connect to (needs ``openssl``); a new
  one each time (rotation), or with ``--keep`` only when NAME has no current one (signed by
  the CA, for the same hosts, valid for 30 more days: docker-compose.yml's one-shot);
- ``acl`` prints the access control of the folder's identities (a router's ``access_control``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from realtime_worker.io import zenoh_auth


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = subparsers.add_parser(
        "credentials", help="create, rotate and certify the zenoh identities of a site")
    p.add_argument("action", choices=("init", "rotate", "certs", "acl"))
    p.add_argument("--dir", required=True, type=Path, help="credentials folder")
    p.add_argument("--backend", action="append", default=[],
                   help="init: a backend identity (backend or backend-<name>), repeatable")
    p.add_argument("--bench", action="append", default=[],
                   help="init: a bench whose worker gets identity worker-<bench>, repeatable")
    p.add_argument("--router", action="store_true", help="init: also a site router identity")
    p.add_argument("--identity", action="append", default=None,
                   help="rotate: only this identity (repeatable; default all)")
    p.add_argument("--name", help="certs: the identity the certificate is for")
    p.add_argument("--host", action="append", default=[],
                   help="certs: a host name or address the others connect to, repeatable")
    p.add_argument("--keep", action="store_true",
                   help="certs: keep NAME's certificate if it is signed by the CA, names the "
                        f"same hosts and is valid for {zenoh_auth.RENEW_DAYS} more days")
    p.set_defaults(func=main)
    return p


def main(args: argparse.Namespace) -> int:
    folder: Path = args.dir
    try:
        if args.action == "init":
            names = list(args.backend) + [zenoh_auth.worker_identity(b) for b in args.bench]
            names += [zenoh_auth.ROUTER] if args.router else []
            if not names:
                raise zenoh_auth.CredentialsError("init: give --backend, --bench or --router")
            created = zenoh_auth.init_credentials(folder, names)
            print(f"created: {', '.join(created) or 'none (all existed)'}; "
                  f"identities in {folder}: {', '.join(zenoh_auth.identities(folder))}")
        elif args.action == "rotate":
            rotated = zenoh_auth.rotate_credentials(folder, args.identity)
            print(f"new passwords: {', '.join(rotated)}; restart these processes and the "
                  "listeners they connect to")
        elif args.action == "certs":
            if not args.name or not args.host:
                raise zenoh_auth.CredentialsError("certs: give --name and at least one --host")
            hosts = list(args.host)
            if args.keep and zenoh_auth.certificate_current(folder, args.name, hosts):
                print(f"certificate of {args.name} for {', '.join(hosts)} kept (current)")
            else:
                out = zenoh_auth.make_certificates(folder, args.name, hosts)
                print(f"certificate of {args.name} for {', '.join(hosts)} in {out}")
        else:
            users = zenoh_auth.identities(folder)
            print(json.dumps(zenoh_auth.access_control(users), indent=2))
    except (zenoh_auth.CredentialsError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0
