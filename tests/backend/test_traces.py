"""Decimated traces (`GET /api/runs/{id}/traces`) and the decimated CSV export
(`GET /api/runs/{id}/export.csv?rate_hz=`) from a real MDF4 written by the worker's Recorder;
the run's one duration (model time) in the run record."""

from __future__ import annotations

import io
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from backend.repos import Run, RunStatus
from realtime_worker.contract import RunSpec
from realtime_worker.runtime.recorder import Recorder, run_dir_for
from tests.backend.conftest import Backend


@dataclass(frozen=True)
class Ch:
    name: str
    unit: str


CHANNELS = (Ch("time_s", "s"), Ch("speed_target_mps", "m/s"), Ch("speed_mps", "m/s"),
            Ch("soc", "1"), Ch("ice_torque_nm", "N*m"), Ch("em_torque_nm", "N*m"),
            Ch("gear", "1"), Ch("coolant_temp_k", "K"))


def _row(k: int) -> tuple[float, ...]:
    """Speed ramps 0.01 m/s per row; ICE torque 20 N m with a 300 N m spike at row 1234;
    gear 1 then 2 from row 1250; coolant NaN (a map-ICE run has no engine temperatures)."""
    t = k * 0.001
    return (t, 0.01 * k + 0.5, 0.01 * k, 0.6 - 1e-5 * k, 300.0 if k == 1234 else 20.0,
            -5.0, 1.0 if k < 1250 else 2.0, math.nan)


def _recorded_run(backend: Backend, run_id: str, n: int,
                  results: dict[str, Any] | None = None) -> None:
    rec = Recorder(run_dir_for(backend.settings.runs_dir, run_id), CHANNELS, dt_s=0.001,
                   queue_rows=n + 10)
    rec.start()
    for k in range(n):
        assert rec.push(_row(k))
    rec.close()
    rec.finalise()
    now = time.time()
    backend.client.app.state.services.repo.add_run(Run(
        id=run_id, bench="b1", spec=RunSpec(cycle="nedc", vehicle="v", pace="offline"),
        status=RunStatus.finished, status_reason=None, started_by="otto",
        started_at=now - 100.0, ended_at=now, results=results, recording_path=None))


def test_traces_mean_min_max_per_bucket(backend: Backend) -> None:
    _recorded_run(backend, "run-tr", 2500)
    r = backend.client.get("/api/runs/run-tr/traces", headers=backend.viewer, params={
        "channels": "speed_mps,ice_torque_nm,gear,coolant_temp_k", "rate_hz": 10})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["bucket_s"] == 0.1 and body["rate_hz"] == 10.0 and body["duration_s"] == 2.5
    assert "mean, min and max" in body["method"]
    assert len(body["time_s"]) == 25
    np.testing.assert_allclose(body["time_s"], np.arange(25) * 0.1, atol=1e-9)
    sp = body["channels"]["speed_mps"]
    assert sp["unit"] == "m/s"
    # bucket j holds rows 100j..100j+99: mean 0.01*(100j+49.5), min 0.01*100j, max +0.99
    np.testing.assert_allclose(sp["mean"], 0.01 * (100 * np.arange(25) + 49.5), rtol=1e-6)
    np.testing.assert_allclose(sp["min"], np.arange(25) * 1.0, atol=1e-5)
    np.testing.assert_allclose(sp["max"], np.arange(25) * 1.0 + 0.99, atol=1e-5)
    ice = body["channels"]["ice_torque_nm"]
    assert ice["max"][12] == 300.0 and ice["min"][12] == 20.0  # the spike stays visible
    assert ice["mean"][12] == 20.0 + 280.0 / 100
    assert set(ice["max"][:12] + ice["max"][13:]) == {20.0}
    gear = body["channels"]["gear"]
    assert (gear["min"][12], gear["max"][12], gear["mean"][12]) == (1.0, 2.0, 1.5)
    cool = body["channels"]["coolant_temp_k"]
    assert cool["unit"] == "K" and cool["mean"] == [None] * 25 and cool["max"] == [None] * 25


def test_traces_default_channels_and_viewer_role(backend: Backend) -> None:
    _recorded_run(backend, "run-def", 1000)
    r = backend.client.get("/api/runs/run-def/traces", headers=backend.viewer)
    assert r.status_code == 200, r.text
    assert list(r.json()["channels"]) == ["speed_target_mps", "speed_mps", "soc",
                                          "ice_torque_nm", "em_torque_nm", "gear"]
    assert len(r.json()["time_s"]) == 10  # default 10 Hz over 1 s
    assert backend.client.get("/api/runs/run-def/traces").status_code == 401


def test_traces_refusals_name_the_problem(backend: Backend) -> None:
    _recorded_run(backend, "run-bad", 40_000)  # 40 s
    get = backend.client.get
    url = "/api/runs/run-bad/traces"
    r = get(url, headers=backend.viewer, params={"channels": "speed_mps,rpm,torque"})
    assert r.status_code == 422 and "unknown channel(s) rpm, torque" in r.json()["detail"]
    r = get(url, headers=backend.viewer, params={"rate_hz": 2000})
    assert r.status_code == 422 and "above the recording's own rate (1000 Hz)" in r.text
    for bad in ("0", "-1", "nan", "fast"):
        assert get(url, headers=backend.viewer, params={"rate_hz": bad}).status_code == 422
    r = get(url, headers=backend.viewer, params={"channels": " , "})
    assert r.status_code == 422 and "name at least one channel" in r.text
    # 40 s x 1000 Hz x 7 channels = 280,000 points: refused, with a rate that fits
    seven = "speed_target_mps,speed_mps,soc,ice_torque_nm,em_torque_nm,gear,coolant_temp_k"
    r = get(url, headers=backend.viewer, params={"channels": seven, "rate_hz": 1000})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert "280,000 points asked" in detail and "at most 250,000" in detail, detail
    fit = float(detail.split("rate_hz <= ")[1].split(" ")[0])
    assert get(url, headers=backend.viewer,
               params={"channels": seven, "rate_hz": fit}).status_code == 200
    assert get("/api/runs/nope/traces", headers=backend.viewer).status_code == 404


def test_decimated_csv_export(backend: Backend) -> None:
    _recorded_run(backend, "run-dcsv", 2500)
    full = backend.client.get("/api/runs/run-dcsv/export.csv", headers=backend.viewer)
    assert full.status_code == 200 and len(pd.read_csv(io.StringIO(full.text))) == 2500
    r = backend.client.get("/api/runs/run-dcsv/export.csv", headers=backend.viewer,
                           params={"rate_hz": 10})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/csv")
    assert 'filename="run-dcsv-10hz.csv"' in r.headers["content-disposition"]
    assert r.text.splitlines()[0] == full.text.splitlines()[0]  # the same columns
    frame = pd.read_csv(io.StringIO(r.text))
    assert len(frame) == 25
    np.testing.assert_allclose(frame["time_s [s]"], np.arange(25) * 0.1, atol=1e-12)
    np.testing.assert_allclose(frame["speed_mps [m/s]"], 0.01 * (100 * np.arange(25) + 49.5))
    assert frame["ice_torque_nm [N*m]"][12] == 22.8  # the bucket's mean
    assert frame["coolant_temp_k [K]"].isna().all()
    r = backend.client.get("/api/runs/run-dcsv/export.csv", headers=backend.viewer,
                           params={"rate_hz": 5000})
    assert r.status_code == 422 and "above the recording's own rate" in r.text


def test_duration_is_model_time(backend: Backend) -> None:
    """started_at..ended_at is 100 s of wall time here; the duration is the model's."""
    _recorded_run(backend, "run-dur", 10, results={"duration_s": 1180.0})
    _recorded_run(backend, "run-rec", 10, results={"recovered": True,
                                                   "recording": {"duration_s": 31.5}})
    _recorded_run(backend, "run-none", 10)
    page = backend.client.get("/api/runs", headers=backend.viewer).json()["items"]
    got = {r["id"]: r["duration_s"] for r in page}
    assert got == {"run-dur": 1180.0, "run-rec": 31.5, "run-none": None}
    detail = backend.client.get("/api/runs/run-dur", headers=backend.viewer).json()
    assert detail["duration_s"] == 1180.0


def test_empty_recording_gives_empty_traces(backend: Backend) -> None:
    """A run aborted before its first step has an MDF4 with its channels and no rows."""
    _recorded_run(backend, "run-empty", 0)
    r = backend.client.get("/api/runs/run-empty/traces", headers=backend.viewer,
                           params={"channels": "speed_mps,soc"})
    assert r.status_code == 200, r.text
    assert r.json()["time_s"] == [] and r.json()["channels"]["soc"]["mean"] == []
    r = backend.client.get("/api/runs/run-empty/export.csv", headers=backend.viewer,
                           params={"rate_hz": 10})
    assert r.status_code == 200 and len(r.text.splitlines()) == 1, r.text
