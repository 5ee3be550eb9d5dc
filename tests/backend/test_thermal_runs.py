"""The ICE model of a run through the HTTP API: bad combinations are 422s naming the fields,
and a short accelerated thermal cold start at 10 degC on the REAL worker lands in the history
with its ICE model, start condition (its RunSpec) and thermal KPIs."""

from __future__ import annotations

import json
from typing import Any

import pytest

from tests.backend.conftest import REAL_BENCH, Backend, short_cycle_csv, wait_for

SHA = "a" * 64  # a stored FMU's id (RunSpec.fmu)

pytestmark = pytest.mark.timeout(120)

BAD = [  # (body additions, words the 422 must contain)
    ({"hot_start": True, "start_temp_c": 10.0}, ["hot_start", "start_temp_c"]),
    ({"ice_source": "bench", "ice_model": "thermal"}, ["ice_model", "ice_source=bench"]),
    ({"ice_source": "bench", "start_temp_c": 5.0}, ["start_temp_c", "ice_source=bench"]),
    ({"ice_model": "map", "fmu": SHA}, ["fmu", "ice_model=fmu"]),
    ({"ice_model": "thermal", "fmu": SHA, "hot_start": True, "start_temp_c": 5.0},
     ["fmu applies", "start_temp_c applies", "ice_model=thermal"]),
    ({"ice_model": "map", "hot_start": True}, ["hot_start", "thermal"]),
    ({"ice_model": "thermal", "start_temp_c": 121.0}, ["start_temp_c", "120"]),
    ({"ice_model": "thermal", "start_temp_c": -41.0}, ["start_temp_c", "-40"]),
    ({"ice_model": "diesel"}, ["ice_model"]),
]


def _detail(r: Any) -> str:
    return json.dumps(r.json()["detail"])


def test_bad_ice_combinations_are_422_naming_the_fields(backend: Backend) -> None:
    backend.start_worker()
    c = backend.client
    for extra, words in BAD:
        r = c.post("/api/benches/b1/runs", headers=backend.operator,
                   json={"cycle": "nedc", **extra})
        assert r.status_code == 422, (extra, r.text)
        assert all(w in _detail(r) for w in words), (extra, words, _detail(r))
    # NaN and Infinity are no JSON numbers but Python reads them: named, not a 500
    h = {**backend.operator, "content-type": "application/json"}
    for literal in (b"NaN", b"Infinity"):
        r = c.post("/api/benches/b1/runs", headers=h,
                   content=b'{"cycle": "nedc", "ice_model": "thermal", "start_temp_c": '
                   + literal + b"}")
        assert r.status_code == 422 and "start_temp_c" in r.text, r.text
        assert "finite" in r.text, r.text
    assert c.get("/api/runs", headers=backend.viewer).json()["total"] == 0
    assert backend.bench("b1")["locked_by"] is None
    # hot_start=false beside a temperature is fine (the console sends both for a cold start)
    r = c.post("/api/benches/b1/runs", headers=backend.operator,
               json={"cycle": "nedc", "ice_model": "thermal", "start_temp_c": -7.0,
                     "hot_start": False})
    assert r.status_code == 201, r.text
    run = r.json()
    spec = run["spec"]
    assert (run["ice_model"], spec["start_temp_c"], spec["hot_start"]) == ("thermal", -7.0, False)


def _run(b: Backend, run_id: str) -> dict[str, Any]:
    run: dict[str, Any] = b.client.get(f"/api/runs/{run_id}", headers=b.viewer).json()
    return run


def test_real_worker_thermal_cold_start_at_10c_in_history(backend: Backend) -> None:
    b = backend
    c = b.client
    b.start_real_worker()
    b.upload_cycle("short8", short_cycle_csv(8))
    # an FMU run without an FMU (the vehicle names none): the worker's refusal reaches the
    # caller as the worker's "refused" (409); no run is kept
    r = c.post(f"/api/benches/{REAL_BENCH}/runs", headers=b.operator,
               json={"cycle": "short8", "ice_model": "fmu"})
    assert r.status_code == 409 and r.json()["detail"]["code"] == "refused", r.text
    assert "needs an FMU and its mapping" in _detail(r), r.text
    assert c.get("/api/runs", headers=b.viewer).json()["total"] == 0
    r = c.post(f"/api/benches/{REAL_BENCH}/runs", headers=b.operator,
               json={"cycle": "short8", "pace": "accelerated", "speed_factor": 4.0,
                     "ice_model": "thermal", "start_temp_c": 10.0})
    assert r.status_code == 201, r.text
    run_id = r.json()["id"]
    assert (r.json()["ice_model"], r.json()["spec"]["start_temp_c"]) == ("thermal", 10.0)
    run = wait_for(lambda: (d := _run(b, run_id))["status"] not in ("starting", "running")
                   and d["results"] and d, 60.0, "thermal run ended with results")
    assert run["status"] == "finished", (run["status_reason"], run["events"], run["alarms"])
    assert (run["ice_model"], run["spec"]["start_temp_c"], run["spec"]["hot_start"]) == (
        "thermal", 10.0, None)
    res = run["results"]
    assert res["ice_model"] == "thermal"  # the worker ran what was asked
    # 8 s from a 10 degC soak: the coolant of a ~15 kg block has barely moved
    assert res["coolant_temp_end_c"] == pytest.approx(10.0, abs=5.0)
    assert res["catalyst_heating_phases"] is not None
    # the list shows the same record
    (item,) = c.get("/api/runs", headers=b.viewer).json()["items"]
    assert (item["id"], item["ice_model"], item["spec"]["start_temp_c"]) == (
        run_id, "thermal", 10.0)
