"""The run start body is the RunSpec: its JSON Schema is served for the console, a bad body is
a 422 naming the field, the run stores the spec in one JSON column and the history shows it;
a database made by the schema before the JSON column migrates its runs' columns into it."""

from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path
from typing import Any

import pytest

from backend.db import MIGRATIONS, Database
from backend.repos import Repo, Run, RunStatus
from realtime_worker.contract import RunSpec
from tests.backend.conftest import Backend, wait_for

pytestmark = pytest.mark.timeout(60)


def _detail(r: Any) -> str:
    return json.dumps(r.json()["detail"])


def test_schema_route_serves_the_runspec_schema(backend: Backend) -> None:
    c = backend.client
    assert c.get("/api/runspec/schema").status_code == 401
    schema = c.get("/api/runspec/schema", headers=backend.viewer).json()
    assert schema == RunSpec.model_json_schema()
    assert schema["properties"]["start_temp_c"]["x-applies-when"]["hot_start"] == [False]


@pytest.mark.parametrize(("body", "field", "words"), [
    ({}, "cycle", "Field required"),
    ({"cycle": "../etc/passwd"}, "cycle", "String should match pattern"),
    ({"cycle": "nedc", "vehicle": 7}, "vehicle", "valid string"),
    ({"cycle": "nedc", "pace": "warp"}, "pace", "'realtime', 'accelerated' or 'offline'"),
    ({"cycle": "nedc", "start_temp_c": "10"}, "start_temp_c", "valid number"),
    ({"cycle": "nedc", "ice_model": "thermal", "start_temp_c": 130}, "start_temp_c",
     "less than or equal to 120"),
    ({"cycle": "nedc", "surprise": 1}, "surprise", "Extra inputs are not permitted"),
    ({"cycle": "nedc", "speed_factor": 3.0}, None,
     "speed_factor applies only with pace=accelerated (got pace=realtime)"),
    ({"cycle": "nedc", "ice_model": "map", "hot_start": True}, None,
     "hot_start applies only with ice_model=thermal (got ice_model=map)"),
])
def test_bad_spec_is_422_naming_the_field(backend: Backend, body: dict[str, Any],
                                          field: str | None, words: str) -> None:
    backend.start_worker()
    r = backend.client.post("/api/benches/b1/runs", headers=backend.operator, json=body)
    assert r.status_code == 422, r.text
    locs = [e["loc"] for e in r.json()["detail"]]
    if field is not None:
        assert ["body", field] in locs, locs
    assert words in _detail(r), _detail(r)
    assert backend.client.get("/api/runs", headers=backend.viewer).json()["total"] == 0


def test_start_with_a_spec_stores_it_and_history_shows_it(backend: Backend) -> None:
    backend.start_worker(cycle_s=1.0)
    c = backend.client
    body = {"cycle": "nedc@0:30", "pace": "accelerated", "speed_factor": 2.5,
            "params": {"soc_edrive_min": 0.3}}
    r = c.post("/api/benches/b1/runs", headers=backend.operator, json=body)
    assert r.status_code == 201, r.text
    run = r.json()
    assert run["spec"] == RunSpec.model_validate(body).model_dump(mode="json")
    assert (run["cycle"], run["pace"], run["vehicle"]) == ("nedc@0:30", "accelerated",
                                                           "golf_gte_p2")
    wait_for(lambda: c.get(f"/api/runs/{run['id']}", headers=backend.viewer).json()["status"]
             not in ("starting", "running"), 10.0, "run ended")
    page = c.get("/api/runs?cycle=nedc", headers=backend.viewer).json()  # the whole or a slice
    assert [i["id"] for i in page["items"]] == [run["id"]]
    assert page["items"][0]["spec"]["params"] == {"soc_edrive_min": 0.3}
    assert c.get("/api/runs?cycle=ned", headers=backend.viewer).json()["total"] == 0
    detail = c.get(f"/api/runs/{run['id']}", headers=backend.viewer).json()
    assert detail["spec"]["speed_factor"] == 2.5 and detail["spec"]["cycle"] == "nedc@0:30"
    stored = backend.client.app.state.services.repo.db.connect().execute(
        "SELECT spec_json FROM runs").fetchone()[0]
    assert json.loads(stored) == {"cycle": "nedc@0:30", "pace": "accelerated",
                                  "speed_factor": 2.5, "params": {"soc_edrive_min": 0.3}}


OLD_COLUMNS = ("id, bench, cycle, vehicle, ice_source, pace, status, started_at, results_json, "
               "ice_model, start_temp_c, hot_start, fmu_path, fmu_mapping_path")
OLD_ROWS = [  # (row values after id, the spec it migrates into)
    (("b1", "nedc", "golf_gte_p2", "simulated", "realtime", "finished", 1.0, None,
      None, None, 0, None, None), {"cycle": "nedc"}),
    (("b1", "wltc_class3b", "golf_tsi_conventional", "simulated", "accelerated", "finished",
      2.0, '{"speed_factor": 4.0, "fuel_kg": 0.2}', "thermal", -7.0, 0, None, None),
     {"cycle": "wltc_class3b", "vehicle": "golf_tsi_conventional", "pace": "accelerated",
      "speed_factor": 4.0, "ice_model": "thermal", "start_temp_c": -7.0}),
    (("b2", "up_1", "golf_gte_p2", "simulated", "offline", "aborted", 3.0, None, "thermal",
      None, 1, None, None), {"cycle": "up_1", "pace": "offline", "ice_model": "thermal",
                             "hot_start": True}),
    (("b2", "nedc", "golf_gte_p2", "simulated", "realtime", "finished", 4.0, None, "fmu", None,
      0, "/w/e.fmu", "/w/m.yaml"), {"cycle": "nedc", "ice_model": "fmu"}),  # no path kept
    (("b3", "nedc", "golf_gte_p2", "bench", "realtime", "running", 5.0, None, None, None, 0,
      None, None), {"cycle": "nedc", "ice_source": "bench"}),
]


def test_runs_of_the_old_schema_migrate_into_the_spec_column(tmp_path: Path) -> None:
    path = tmp_path / "old.sqlite3"
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE schema_migrations (version INTEGER PRIMARY KEY, "
                 "applied_at REAL NOT NULL)")
    for version, script in enumerate(MIGRATIONS[:5], start=1):
        conn.executescript(script)
        conn.execute("INSERT INTO schema_migrations VALUES (?, ?)", (version, time.time()))
    for i, (row, _) in enumerate(OLD_ROWS):
        conn.execute(f"INSERT INTO runs ({OLD_COLUMNS}) VALUES ({', '.join('?' * 14)})",
                     (f"r{i}", *row))
    conn.commit()
    conn.close()
    db = Database(path)
    assert db.migrate() == len(MIGRATIONS) >= 6
    cols = {r[1] for r in db.connect().execute("PRAGMA table_info(runs)")}
    assert "spec_json" in cols and not cols & {"cycle", "vehicle", "ice_source", "pace",
                                                "ice_model", "start_temp_c", "hot_start",
                                                "fmu_path", "fmu_mapping_path"}
    repo = Repo(db)
    for i, (_, spec) in enumerate(OLD_ROWS):
        run = repo.get_run(f"r{i}")
        assert run is not None and run.spec == RunSpec.model_validate(spec), (i, run)
        stored = db.connect().execute("SELECT spec_json FROM runs WHERE id = ?",
                                      (f"r{i}",)).fetchone()[0]
        doc = json.loads(stored)  # the spec's values, no nulls
        assert doc.items() >= spec.items() and None not in doc.values(), doc
    assert repo.get_run("r1").ice_model == "thermal"  # type: ignore[union-attr]
    assert repo.get_run("r0").ice_model is None  # type: ignore[union-attr]
    total, runs = repo.list_runs(bench=None, status=None, cycle="nedc", limit=10, offset=0)
    assert (total, sorted(r.id for r in runs)) == (3, ["r0", "r3", "r4"])
    # new runs go in beside the migrated ones
    repo.add_run(Run("r9", "b1", RunSpec(cycle="nedc@0:5"), RunStatus.starting, None, "otto",
                     time.time(), None, None, None))
    assert repo.list_runs(bench="b1", status=None, cycle="nedc", limit=10, offset=0)[0] == 2
    db.close()
