"""Bad input gets a clear 4xx and changes nothing."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.backend.conftest import Backend
from tests.helpers import free_port, wait_for

pytestmark = pytest.mark.timeout(60)

GOOD_CSV = b"time_s,speed_kmh\n0,0\n1,3.6\n2,7.2\n3,0\n"


def _nothing_changed(backend: Backend) -> None:
    c = backend.client
    assert c.get("/api/runs", headers=backend.viewer).json()["total"] == 0
    names = {x["name"] for x in c.get("/api/cycles", headers=backend.viewer).json()}
    assert not any(n.startswith("bad") for n in names)


def test_malformed_and_wrong_types(backend: Backend) -> None:
    backend.start_worker()
    c = backend.client
    h = {**backend.operator, "content-type": "application/json"}
    r = c.post("/api/benches/b1/runs", headers=h, content=b"{not json")
    assert r.status_code == 422 and "json" in r.text.lower()
    # NaN is no JSON number, but Python reads it: a 422 that names it, not a 500
    r = c.post("/api/benches/b1/runs", headers=h,
               content=b'{"cycle": "nedc", "pace": "accelerated", "speed_factor": NaN}')
    assert r.status_code == 422 and "speed_factor" in r.text, r.text
    for body in ({"cycle": 5}, {"cycle": "nedc", "pace": "warp"},
                 {"cycle": "nedc", "ice_source": "diesel"}, {"cycle": "nedc", "extra": 1},
                 {"cycle": "nedc", "speed_factor": -1}, {}):
        r = c.post("/api/benches/b1/runs", headers=backend.operator, json=body)
        assert r.status_code == 422, (body, r.text)
    r = c.patch("/api/benches/b1/params", headers=backend.operator,
                json={"values": {"soc_target": [1, 2]}})
    assert r.status_code == 422
    r = c.patch("/api/benches/b1/params", headers=backend.operator, json={"values": {}})
    assert r.status_code == 422
    r = c.post("/api/benches/b1/warp", headers=backend.operator)
    assert r.status_code == 422
    assert c.get("/api/benches/b1/audit", headers=backend.viewer).json() == []
    assert backend.bench("b1")["status"]["state"] == "idle"
    _nothing_changed(backend)


def test_bad_parameter_values_are_422_naming_value_and_range(backend: Backend) -> None:
    """A value the definitions rule out is the caller's error (422), not a bench conflict:
    the message names the parameter, the value and the allowed range with its unit; nothing
    is applied (a batch is all or nothing) and every edit is audited as refused."""
    backend.start_worker(cycle_s=60.0)  # long enough to edit while running
    c = backend.client
    before = {p["name"]: p["value"] for p in
              c.get("/api/benches/b1/params", headers=backend.viewer).json()["parameters"]}
    cases = [  # (values, bad name, what the message must say)
        ({"ice_on_power_w": 60000.0}, "ice_on_power_w",
         ["ice_on_power_w = 60000.0", "above upper bound 50000", "from 0 to 50000 W"]),
        ({"soc_target": 0.1}, "soc_target", ["soc_target = 0.1", "below lower bound 0.3",
                                             "from 0.3 to 0.8"]),
        ({"ice_on_power_w": "lots"}, "ice_on_power_w",
         ["ice_on_power_w = 'lots'", "expected number, got str", "from 0 to 50000 W"]),
        ({"soc_target": True}, "soc_target", ["expected number, got bool"]),
        ({"warp_factor": 9}, "warp_factor",
         ["unknown parameter 'warp_factor'", "known: final_drive_ratio, ice_on_power_w"]),
        # a valid edit in a batch with a bad one is not applied either
        ({"soc_target": 0.5, "ice_on_power_w": -1.0}, "ice_on_power_w",
         ["ice_on_power_w = -1.0", "below lower bound 0", "from 0 to 50000 W"]),
    ]
    for values, bad, says in cases:
        r = c.patch("/api/benches/b1/params", headers=backend.operator,
                    json={"values": values})
        assert r.status_code == 422, (values, r.text)
        detail = r.json()["detail"]
        for text in says:
            assert text in detail["message"], (text, detail["message"])
            assert text in detail["refused"][bad], (text, detail["refused"])
        assert detail["accepted"] == {} and set(detail["refused"]) == set(values)
        assert all(not ch["accepted"] for ch in detail["changes"])
    # NaN and Infinity (Python's json reads them): refused at the boundary, a clear 422
    for raw in (b'{"values": {"soc_target": NaN}}', b'{"values": {"soc_target": -Infinity}}'):
        r = c.patch("/api/benches/b1/params", content=raw,
                    headers={**backend.operator, "content-type": "application/json"})
        assert r.status_code == 422 and "finite number" in r.text, r.text
    after = {p["name"]: p["value"] for p in
             c.get("/api/benches/b1/params", headers=backend.viewer).json()["parameters"]}
    assert after == before  # the worker applied none of them
    audit = c.get("/api/benches/b1/audit", headers=backend.viewer).json()
    assert len(audit) == sum(len(v) for v, _, _ in cases)
    assert not any(row["accepted"] for row in audit)
    mixed = [row for row in audit if row["name"] == "soc_target" and row["new"] == 0.5]
    assert mixed and "ice_on_power_w" in mixed[0]["reason"], mixed  # refused with its batch
    # a genuine conflict stays 409: a frozen (live=false) parameter while a run is active
    r = c.post("/api/benches/b1/runs", headers=backend.operator, json={"cycle": "nedc"})
    assert r.status_code == 201, r.text
    wait_for(lambda: backend.bench("b1")["status"]["state"] == "running", 10.0, "running")
    r = c.patch("/api/benches/b1/params", headers=backend.operator,
                json={"values": {"final_drive_ratio": 4.0}})
    assert r.status_code == 409 and "not live-editable" in r.text, r.text
    r = c.patch("/api/benches/b1/params", headers=backend.operator,
                json={"values": {"soc_target": 0.5}})
    assert r.status_code == 200, r.text


def test_unknown_bench_and_cycle(backend: Backend) -> None:
    backend.start_worker()
    c = backend.client
    r = c.post("/api/benches/nowhere/runs", headers=backend.operator, json={"cycle": "nedc"})
    assert r.status_code == 404 and "unknown bench" in r.text
    r = c.post("/api/benches/b1/runs", headers=backend.operator, json={"cycle": "atlantis"})
    assert r.status_code == 404 and "unknown cycle" in r.text
    r = c.post("/api/benches/b1/runs", headers=backend.operator,
               json={"cycle": "nedc", "vehicle": "batmobile"})
    assert r.status_code == 404 and "unknown vehicle" in r.text
    r = c.post("/api/benches/b1/runs", headers=backend.operator,
               json={"cycle": "nedc", "vehicle": "../../etc/passwd"})
    assert r.status_code == 422 and ["body", "vehicle"] in [e["loc"] for e in r.json()["detail"]]
    listed = {v["name"]: v for v in c.get("/api/vehicles", headers=backend.viewer).json()}
    assert {n: listed[n]["topology"] for n in ("golf_gte_p2", "golf_tsi_conventional",
                                               "prius3_power_split", "qashqai_epower_series")
            } == {"golf_gte_p2": "parallel_p2", "golf_tsi_conventional": "conventional",
                  "prius3_power_split": "power_split", "qashqai_epower_series": "series"}
    assert all(v["error"] is None and v["description"] for v in listed.values()), listed
    r = c.post("/api/benches/B%20AD/runs", headers=backend.operator, json={"cycle": "nedc"})
    assert r.status_code == 400 and "invalid bench name" in r.text
    assert c.get("/api/benches/nowhere/params", headers=backend.viewer).status_code == 404
    assert c.get("/api/runs/nope", headers=backend.viewer).status_code == 404
    _nothing_changed(backend)


def test_uploads(backend: Backend) -> None:
    c = backend.client
    op = backend.operator

    def up(name: str, data: bytes) -> object:
        return c.post("/api/cycles", headers=op, data={"name": name},
                      files={"file": (f"{name}.csv", data, "text/csv")})

    r = up("bad1", b"time_s,speed_kmh\n0,0\n1,abc\n2,-5\n0,1\n")
    assert r.status_code == 422
    errors = r.json()["detail"]["errors"]
    assert [e[0] for e in errors] == [3, 4, 5]
    assert "not a number" in errors[0][1] and "negative" in errors[1][1]
    r = up("bad2", b"\xff\xfe\x00garbage")
    assert r.status_code == 422 and "UTF-8" in r.text
    r = up("bad3", b"t,v\n0,0\n")
    assert r.status_code == 422 and "header" in r.text
    big = b"time_s,speed_kmh\n" + b"".join(f"{i},1\n".encode() for i in range(300_000))
    assert len(big) > backend.settings.max_upload_bytes
    r = up("bad4", big)
    assert r.status_code == 413
    for name in ("../etc", "a/b", "..", ".hidden", "x" * 80):
        r = up(name, GOOD_CSV)
        assert r.status_code in (400, 422), (name, r.status_code)
    _nothing_changed(backend)
    assert not (backend.settings.uploads_dir).exists() or not any(
        backend.settings.uploads_dir.iterdir())

    r = up("mine", GOOD_CSV)
    assert r.status_code == 201, r.text
    assert r.json()["stats"]["n_samples"] == 4
    assert up("mine", GOOD_CSV).status_code == 409
    assert up("nedc", GOOD_CSV).status_code == 409
    listed = {x["name"]: x for x in c.get("/api/cycles", headers=backend.viewer).json()}
    assert listed["mine"]["source"] == "upload" and listed["nedc"]["source"] == "builtin"
    assert listed["nedc"]["stats"]["duration_s"] > 1000
    # someone else's upload cannot be deleted; a built-in neither
    assert c.delete("/api/cycles/mine", headers=backend.operator2).status_code == 403
    assert c.delete("/api/cycles/nedc", headers=op).status_code == 403
    assert c.delete("/api/cycles/mine", headers=op).status_code == 200
    assert not backend.settings.uploads_dir.joinpath("mine.csv").exists()


def test_path_tricks_and_delete_confirmation(backend: Backend) -> None:
    c = backend.client
    v = backend.viewer
    for url in ("/api/runs/..%2F..%2Fetc%2Fpasswd/recording.mf4",
                "/api/runs/..%2Fhevbench.sqlite3/export.csv",
                "/api/runs/%2E%2E/recording.mf4",
                "/api/runs/a%00b/recording.mf4"):
        r = c.get(url, headers=v)
        assert 400 <= r.status_code < 500, (url, r.status_code)
        assert b"root:" not in r.content and b"SQLite" not in r.content
    r = c.delete("/api/runs/..%2F..", headers=backend.operator)
    assert r.status_code in (400, 404)
    assert backend.settings.database_path.exists()


def test_body_limit(backend: Backend) -> None:
    r = backend.client.post("/api/auth/login", content=b"x" * 300_000,
                            headers={"content-type": "application/json"})
    assert r.status_code == 413


def test_a_vehicle_file_that_does_not_validate_is_listed_with_the_reason(tmp_path: Path) -> None:
    """The vehicle list reads every file: a broken one is listed (so the operator sees it is
    there) with the validation message, not left out and not a 500."""
    import shutil

    from fastapi.testclient import TestClient

    from backend.app import create_app
    from tests.backend.conftest import REPO, make_settings

    vdir = tmp_path / "vehicles"
    vdir.mkdir()
    shutil.copy(REPO / "configs" / "vehicles" / "golf_tsi_conventional.yaml", vdir)
    (vdir / "broken.yaml").write_text("name: broken\ntopology: hovercraft\n")
    port = free_port()
    settings = make_settings(tmp_path, port, vehicles_dir=vdir)
    with TestClient(create_app(settings)) as client:
        b = Backend(client, settings, port)
        r = client.get("/api/vehicles", headers=b.viewer)
    assert r.status_code == 200, r.text
    listed = r.json()
    assert [v["name"] for v in listed] == ["broken", "golf_tsi_conventional"]
    assert listed[0]["topology"] is None and "topology" in listed[0]["error"]
    assert str(tmp_path) not in listed[0]["error"]  # no server path in the message
    assert listed[1]["topology"] == "conventional" and listed[1]["error"] is None
