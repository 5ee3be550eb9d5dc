"""SQLite storage: WAL, versioned migrations applied once, one connection per thread."""

from __future__ import annotations

import threading
import time
from pathlib import Path

from backend.db import MIGRATIONS, Database
from backend.repos import Repo, Role, Run, RunStatus
from backend.security import hash_password, verify_password
from realtime_worker.contract import RunSpec


def test_migrations_once_wal_and_threads(tmp_path: Path) -> None:
    db = Database(tmp_path / "x.sqlite3")
    assert db.migrate() == len(MIGRATIONS)
    assert db.migrate() == len(MIGRATIONS)  # idempotent
    conn = db.connect()
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    rows = conn.execute("SELECT version FROM schema_migrations").fetchall()
    assert [r[0] for r in rows] == list(range(1, len(MIGRATIONS) + 1))
    repo = Repo(db)
    seen: list[int] = []

    def writer(i: int) -> None:
        seen.append(id(db.connect()))
        repo.add_event("b1", None, "info", f"event {i}")

    threads = [threading.Thread(target=writer, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=10)
    assert len(set(seen)) == 8 and id(conn) not in seen
    assert conn.execute("SELECT COUNT(*) FROM events").fetchone()[0] == 8
    db.close()


def test_passwords_hashed_and_run_roundtrip(tmp_path: Path) -> None:
    db = Database(tmp_path / "x.sqlite3")
    db.migrate()
    repo = Repo(db)
    user = repo.add_user("otto", Role.operator, hash_password("secret-pass"))
    stored = repo.user_by_name("otto")
    assert stored is not None and stored.password_hash != "secret-pass"
    assert stored.password_hash is not None and stored.password_hash.startswith("$argon2id$")
    assert verify_password(stored.password_hash, "secret-pass")
    assert not verify_password(stored.password_hash, "wrong")
    run = Run("r1", "b1", RunSpec(cycle="nedc"), RunStatus.running,
              None, user.username, time.time(), None, None, None)
    repo.add_run(run)
    repo.update_run("r1", status=RunStatus.finished, results={"fuel_g": 1.5})
    got = repo.get_run("r1")
    assert got is not None and got.status is RunStatus.finished and got.ended_at is not None
    assert got.results == {"fuel_g": 1.5}
    repo.audit(username="otto", bench="b1", run_id="r1", name="soc_target", old=0.6, new=0.5,
               accepted=True, reason=None)
    assert repo.audit_trail("b1", 10, 0)[0]["new"] == 0.5
    assert repo.delete_run("r1") and repo.get_run("r1") is None
    db.close()
