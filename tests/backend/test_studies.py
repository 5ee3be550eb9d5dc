"""/api/studies against a real backend (TestClient, SQLite): study files uploaded and
checked, a tiny study launched as a real ``python -m realtime_worker study`` child on a real
Dask LocalCluster (TLS), its progress, results table and plots read by a viewer; role checks,
bad study files and payloads refused naming the problem, cancel, and a study the backend
was running when it stopped (cleanly, or killed) shown as interrupted after the restart and
resumed to the end (its finished points from the cache)."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.db import Database
from backend.launcher import settings_env
from backend.repos import Repo, Role
from backend.security import hash_password
from tests.backend.conftest import REPO, Backend, make_settings
from tests.helpers import backend_healthy, free_port, wait_for

# 2 points x a 20 s slice at 10 ms: seconds of work; two objectives: a Pareto plot too
TINY = """
name: tiny
description: two DoH levels on the first 20 s of the NEDC
vehicle: golf_gte_p2
cycles: [nedc@0:20]
dt_s: 0.01
factors:
  - {path: hybridisation.doh, values: [0.2, 0.4]}
objectives: [fuel_l_per_100km_soc_corrected, electric_energy_kwh]
"""
# more points of a longer slice, run one at a time: stopped after its first point
LONGER = """
name: longer
cycles: [nedc@0:60]
dt_s: 0.01
factors:
  - {path: hybridisation.doh, values: [0.15, 0.2, 0.25, 0.3, 0.35, 0.4]}
"""
STUDY_S = 300.0  # a bound for a study to end on the shared 2-core machine, not a speed check


def _settings(tmp: Path, port: int) -> Any:
    folder = tmp / "studies"  # the studies folder offered: empty (uploads only)
    folder.mkdir(exist_ok=True)
    return make_settings(tmp, port, studies_dir=folder, study_workers=1)


@pytest.fixture
def be(tmp_path: Path) -> Iterator[Backend]:
    port = free_port()
    settings = _settings(tmp_path, port)
    with TestClient(create_app(settings)) as client:
        yield Backend(client, settings, port)


def _upload(b: Backend, text: str, who: dict[str, str], name: str = "s.yaml") -> Any:
    return b.client.post("/api/studies/files", headers=who,
                         files={"file": (name, text.encode(), "application/yaml")})


def _study(b: Backend, study_id: str) -> dict[str, Any]:
    r = b.client.get(f"/api/studies/{study_id}", headers=b.viewer)
    assert r.status_code == 200, r.text
    got: dict[str, Any] = r.json()
    return got


def _wait_state(b: Backend, study_id: str, states: tuple[str, ...]) -> dict[str, Any]:
    seen: dict[str, Any] = {}

    def reached() -> bool:
        seen.update(_study(b, study_id))
        return seen["state"] in states

    wait_for(reached, STUDY_S, f"study {study_id} {' or '.join(states)}", poll_s=0.1)
    return seen


def _log(b: Backend, study_id: str) -> str:
    r = b.client.get(f"/api/studies/{study_id}/files/study.log", headers=b.viewer)
    return r.text if r.status_code == 200 else "(no log)"


def test_operator_launches_a_tiny_study_and_a_viewer_sees_it(be: Backend) -> None:
    r = _upload(be, TINY, be.viewer)
    assert r.status_code == 403, r.text
    r = _upload(be, TINY, be.operator, "tiny.yaml")
    assert r.status_code == 201, r.text
    f = r.json()
    assert (f["name"], f["source"], f["owner"], f["points"], f["design"]) == (
        "tiny", "uploaded", "otto", 2, "full_factorial")
    assert _upload(be, TINY, be.operator).status_code == 409  # the name is taken
    files = be.client.get("/api/studies/files", headers=be.viewer).json()
    assert [x["name"] for x in files] == ["tiny"]

    r = be.client.post("/api/studies", headers=be.viewer, json={"file": "tiny"})
    assert r.status_code == 403 and "needs operator" in r.json()["detail"]
    r = be.client.post("/api/studies", headers=be.operator, json={"file": "tiny"})
    assert r.status_code == 202, r.text
    study_id = r.json()["id"]
    assert r.json()["state"] in ("queued", "running")
    assert r.json()["progress"]["total"] == 2

    end = _wait_state(be, study_id, ("done", "failed", "cancelled", "interrupted"))
    assert end["state"] == "done", _log(be, study_id)
    assert end["progress"]["total"] == 2 and end["progress"]["done"] == 2
    assert end["progress"]["failed"] == 0
    assert end["plots"] == ["study.png", "pareto.png", "fig5_points.png", "index.html"]

    res = be.client.get(f"/api/studies/{study_id}/results", headers=be.viewer).json()
    assert res["complete"] and res["total"] == 2 and len(res["rows"]) == 2
    assert "factor.hybridisation.doh" in res["columns"]
    assert sorted(row["factor.hybridisation.doh"] for row in res["rows"]) == [0.2, 0.4]
    assert all(row["error"] is None and row["trace_violation_share"] == 0.0
               for row in res["rows"])
    page = be.client.get(f"/api/studies/{study_id}/results?offset=1&limit=1",
                         headers=be.viewer).json()
    assert page["total"] == 2 and page["rows"] == res["rows"][1:]

    for name in ("study.png", "fig5_points.png"):
        png = be.client.get(f"/api/studies/{study_id}/files/{name}", headers=be.viewer)
        assert png.status_code == 200 and png.headers["content-type"] == "image/png"
        assert png.content.startswith(b"\x89PNG")
    html = be.client.get(f"/api/studies/{study_id}/files/index.html", headers=be.viewer)
    assert html.status_code == 200 and "pareto.png" in html.text
    assert "script-src" not in html.headers["content-security-policy"]
    assert be.client.get(f"/api/studies/{study_id}/files/study.yaml",
                         headers=be.viewer).status_code == 404
    assert be.client.get(f"/api/studies/{study_id}/results").status_code == 401

    trail = be.client.get("/api/studies/audit", headers=be.viewer).json()
    assert [(a["name"], a["username"], a["run_id"], a["accepted"]) for a in trail] == [
        ("study.launch", "otto", study_id, True)]
    listed = be.client.get("/api/studies", headers=be.viewer).json()
    assert [s["id"] for s in listed] == [study_id]


@pytest.mark.parametrize(("text", "status", "message"), [
    ("name: x\ncycles: [nedc]\nfactors:\n  - {path: body.mass_kg, range: [1500, 1400]}\n"
     "design: {kind: latin_hypercube, samples: 4}\n", 422, "range low must be below high"),
    ("name: x\nvehicle: batmobile\ncycles: [nedc]\nfactors:\n  - {path: body.mass_kg, "
     "values: [1400]}\n", 422, "unknown vehicle 'batmobile'"),
    ("name: x\ncycles: [atlantis]\nfactors:\n  - {path: body.mass_kg, values: [1400]}\n",
     422, "atlantis"),
    ("name: x\ncycles: [nedc]\nfactorz: 1\n", 422, "factorz"),
    ("name: x\ncycles: [nedc\n", 422, "not valid YAML"),
    ("name: x\ncycles: [nedc]\nfactors: 3\n", 422, "factors"),
])
def test_bad_study_files_are_refused_naming_the_problem(be: Backend, text: str, status: int,
                                                        message: str) -> None:
    r = _upload(be, text, be.operator, "bad.yaml")
    assert r.status_code == status, r.text
    assert message in r.json()["detail"] and "bad.yaml" in r.json()["detail"]
    assert be.client.get("/api/studies/files", headers=be.viewer).json() == []


def test_bad_launch_payloads(be: Backend) -> None:
    r = be.client.post("/api/studies/files", headers=be.operator,
                       files={"file": ("x.yaml", b"\xff\xfe name", "application/yaml")})
    assert r.status_code == 422 and "not UTF-8" in r.json()["detail"]
    r = be.client.post("/api/studies", headers=be.operator, json={"file": "nosuch"})
    assert r.status_code == 422 and "no study file 'nosuch'" in r.json()["detail"]
    r = be.client.post("/api/studies", headers=be.operator, json={"file": "x", "extra": 1})
    assert r.status_code == 422 and "extra" in r.text
    r = be.client.post("/api/studies", headers=be.operator, json={})
    assert r.status_code == 422 and "file" in r.text
    assert be.client.get("/api/studies/nosuch", headers=be.viewer).status_code == 404
    assert be.client.post("/api/studies/../x/cancel", headers=be.operator).status_code == 404
    assert be.client.get("/api/studies", headers=be.viewer).json() == []


def test_cancel_interrupt_by_a_restart_and_resume(tmp_path: Path) -> None:
    port = free_port()
    settings = _settings(tmp_path, port)
    with TestClient(create_app(settings)) as client:
        be = Backend(client, settings, port)
        assert _upload(be, LONGER, be.operator).status_code == 201
        # cancel: a running study; the viewer may not, a second cancel is refused
        first = be.client.post("/api/studies", headers=be.operator,
                               json={"file": "longer"}).json()["id"]
        _wait_state(be, first, ("running",))
        # one study at a time (STUDY_MAX_RUNNING 1): another waits, queued; cancelled so
        queued = be.client.post("/api/studies", headers=be.operator,
                                json={"file": "longer"}).json()["id"]
        assert _study(be, queued)["state"] == "queued"
        r = be.client.post(f"/api/studies/{queued}/cancel", headers=be.operator)
        assert r.status_code == 200 and r.json()["state"] == "cancelled"
        assert _study(be, first)["state"] == "running"
        r = be.client.post(f"/api/studies/{first}/cancel", headers=be.viewer)
        assert r.status_code == 403
        r = be.client.post(f"/api/studies/{first}/cancel", headers=be.operator)
        assert r.status_code == 200 and r.json()["state"] in ("cancelling", "cancelled")
        end = _wait_state(be, first, ("cancelled", "done", "failed"))
        assert end["state"] == "cancelled" and end["reason"] == "cancelled by otto"
        r = be.client.post(f"/api/studies/{first}/cancel", headers=be.operator)
        assert r.status_code == 409 and "cancelled" in r.json()["detail"]
        # a second one runs its first point, then the backend stops
        second = be.client.post("/api/studies", headers=be.admin,
                                json={"file": "longer"}).json()["id"]
        wait_for(lambda: (_study(be, second)["progress"] or {}).get("done", 0) >= 1, STUDY_S,
                 "the second study's first point", poll_s=0.05)
    with TestClient(create_app(settings)) as client:
        be = Backend.__new__(Backend)  # the same users: log in again
        be.client = client
        be.operator = _login(client, "otto")
        be.viewer = _login(client, "vera")
        got = _study(be, second)
        assert got["state"] == "interrupted" and "resume" in got["reason"]
        assert got["progress"]["done"] >= 1
        r = be.client.post(f"/api/studies/{second}/resume", headers=be.viewer)
        assert r.status_code == 403
        r = be.client.post(f"/api/studies/{second}/resume", headers=be.operator)
        assert r.status_code == 200, r.text
        end = _wait_state(be, second, ("done", "failed", "cancelled", "interrupted"))
        assert end["state"] == "done", _log(be, second)
        assert end["progress"]["done"] == 6 and end["progress"]["cached"] >= 1
        res = be.client.get(f"/api/studies/{second}/results", headers=be.viewer).json()
        assert res["total"] == 6 and res["complete"]
        trail = be.client.get("/api/studies/audit", headers=be.viewer).json()
        assert [(a["name"], a["username"], a["run_id"]) for a in reversed(trail)] == [
            ("study.launch", "otto", first), ("study.launch", "otto", queued),
            ("study.cancel", "otto", queued), ("study.cancel", "otto", first),
            ("study.cancel", "otto", first), ("study.launch", "admin", second),
            ("study.resume", "otto", second)]
        assert [a["accepted"] for a in reversed(trail)] == [True] * 4 + [False, True, True]
        r = be.client.delete(f"/api/studies/{second}", headers=be.viewer)
        assert r.status_code == 403
        r = be.client.delete(f"/api/studies/{second}", headers=be.operator)
        assert r.status_code == 403 and "launched by admin" in r.json()["detail"]


def _login(client: Any, user: str) -> dict[str, str]:
    r = client.post("/api/auth/login", json={"username": user, "password": "secret-pass"})
    assert r.status_code == 200, r.text
    client.cookies.clear()
    return {"Authorization": f"Bearer {r.json()['token']}"}


def _group(pgid: int) -> list[int]:
    """The processes of process group ``pgid`` (/proc/<pid>/stat's fifth field)."""
    out = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            stat = (proc / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(proc.name))
    return out


def test_a_killed_backend_leaves_no_study_behind_and_it_resumes(tmp_path: Path) -> None:
    """``python -m backend`` killed (SIGKILL) while a study runs: the study's processes (the
    study and its Dask workers) end with it; the next start shows it interrupted and Resume
    runs it to the end."""
    port = free_port()
    settings = _settings(tmp_path, port).model_copy(update={"port": free_port()})
    db = Database(settings.database_path)
    db.migrate()
    Repo(db).add_user("otto", Role.operator, hash_password("secret-pass"))
    db.close()
    env = {**os.environ, **settings_env(settings), "PYTHONPATH": str(REPO)}
    base = f"http://127.0.0.1:{settings.port}"
    proc = subprocess.Popen([sys.executable, "-m", "backend"], env=env, cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for(lambda: backend_healthy(base), 60.0, "backend up")
        with httpx.Client(base_url=base, timeout=10) as c:
            r = c.post("/api/auth/login", json={"username": "otto", "password": "secret-pass"})
            c.headers["Authorization"] = f"Bearer {r.json()['token']}"
            c.cookies.clear()
            r = c.post("/api/studies/files",
                       files={"file": ("s.yaml", LONGER.encode(), "application/yaml")})
            assert r.status_code == 201, r.text
            study_id = c.post("/api/studies", json={"file": "longer"}).json()["id"]
            wait_for(lambda: (c.get(f"/api/studies/{study_id}").json()["progress"] or {})
                     .get("done", 0) >= 1, STUDY_S, "the study's first point", poll_s=0.05)
        with sqlite3.connect(settings.database_path) as conn:
            pid = conn.execute("SELECT pid FROM studies WHERE id = ?", (study_id,)).fetchone()[0]
        assert len(_group(pid)) >= 2, "the study and its Dask worker, one process group"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=15)
    wait_for(lambda: not _group(pid), 60.0, f"study process group {pid} gone")
    with TestClient(create_app(settings)) as client:
        be = Backend.__new__(Backend)
        be.client = client
        be.viewer = be.operator = _login(client, "otto")
        got = _study(be, study_id)
        assert got["state"] == "interrupted" and "resume" in got["reason"]
        assert got["progress"]["done"] >= 1
        assert client.post(f"/api/studies/{study_id}/resume",
                           headers=be.operator).status_code == 200
        end = _wait_state(be, study_id, ("done", "failed", "cancelled", "interrupted"))
        assert end["state"] == "done", _log(be, study_id)
        assert end["progress"]["done"] == 6 and end["progress"]["cached"] >= 1


def _upload_and_run_tiny(be: Backend) -> tuple[dict[str, Any], str]:
    """Upload TINY, launch it, wait until it ends: (its final state, its id)."""
    assert _upload(be, TINY, be.operator).status_code == 201
    study_id = be.client.post("/api/studies", headers=be.operator,
                              json={"file": "tiny"}).json()["id"]
    return _wait_state(be, study_id, ("done", "failed", "cancelled", "interrupted")), study_id


def test_a_study_runs_on_the_configured_tls_scheduler(tmp_path: Path) -> None:
    """``HEVBENCH_STUDY_SCHEDULER`` with its certificate files: the study's points run on that
    scheduler's worker (``dask scheduler`` / ``dask worker`` processes, loopback, TLS with
    client certificates), not on a LocalCluster of the study's own."""
    from dask.distributed import Client, Security

    from tests.helpers import dask_tls_cluster

    with dask_tls_cluster(tmp_path, REPO) as (addr, pem):
        sec = Security(require_encryption=True, tls_ca_file=pem["ca"],
                       tls_client_cert=pem["cert"], tls_client_key=pem["key"])
        port = free_port()
        settings = _settings(tmp_path, port).model_copy(update={
            "study_scheduler": addr, "study_tls_ca_file": Path(pem["ca"]),
            "study_tls_cert": Path(pem["cert"]), "study_tls_key": Path(pem["key"])})
        with TestClient(create_app(settings)) as client:
            be = Backend(client, settings, port)
            end, study_id = _upload_and_run_tiny(be)
            assert end["state"] == "done", _log(be, study_id)
        with Client(addr, timeout=5, security=sec) as c:
            prefixes = c.run_on_scheduler(lambda dask_scheduler: list(
                dask_scheduler.task_prefixes))
        assert "run_point" in prefixes


def test_study_scheduler_settings_are_checked(tmp_path: Path) -> None:
    import pydantic

    with pytest.raises(pydantic.ValidationError, match="go together"):
        make_settings(tmp_path, free_port(), study_scheduler="tls://127.0.0.1:8786",
                      study_tls_ca_file=tmp_path / "ca.pem")
    with pytest.raises(pydantic.ValidationError, match="only tls://"):
        make_settings(tmp_path, free_port(), study_scheduler="tcp://127.0.0.1:8786")
    with pytest.raises(pydantic.ValidationError, match="set it too"):
        make_settings(tmp_path, free_port(), study_tls_ca_file=tmp_path / "a",
                      study_tls_cert=tmp_path / "b", study_tls_key=tmp_path / "c")


def test_a_study_that_cannot_run_fails_with_the_reason(tmp_path: Path) -> None:
    """The scheduler's certificate files missing: the study process refuses at once; the
    study is failed and its reason is the process's own message."""
    port = free_port()
    settings = _settings(tmp_path, port).model_copy(update={
        "study_scheduler": "tls://127.0.0.1:8786", "study_tls_ca_file": tmp_path / "no-ca.pem",
        "study_tls_cert": tmp_path / "no-cert.pem", "study_tls_key": tmp_path / "no-key.pem"})
    with TestClient(create_app(settings)) as client:
        be = Backend(client, settings, port)
        end, study_id = _upload_and_run_tiny(be)
        assert end["state"] == "failed"
        assert "exited with 2" in end["reason"] and "no-ca.pem: no such file" in end["reason"]
        r = be.client.post(f"/api/studies/{study_id}/resume", headers=be.operator)
        assert r.status_code == 200 and r.json()["state"] in ("queued", "running", "failed")
