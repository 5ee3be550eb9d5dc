"""The backend against the REAL worker process (``python -m realtime_worker serve``, virtual
bench) over real zenoh on loopback, real SQLite, the real Rerun process: a short custom cycle
from start to finished over the WebSocket, history with KPIs, the MDF4 opened with asammdf,
live parameter edits (accepted / refused, audited, in the recording's events), Rerun telemetry
read back from the saved .rrd, a killed backend and a killed (SIGKILL) or hung (SIGSTOP) worker.

Runs use accelerated pace on a short uploaded cycle so each worker run lasts a few seconds."""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from asammdf import MDF
from fastapi.testclient import TestClient

from backend.app import create_app
from tests.backend.conftest import (
    REAL_BENCH,
    Backend,
    free_port,
    make_settings,
    short_cycle_csv,
    wait_for,
)
from tests.backend.test_live_view import check_viewer_matches_recording
from tests.backend.test_rerun_bridge import _series

pytestmark = pytest.mark.timeout(120)
B = REAL_BENCH
RUN_ARGS = {"cycle": "short8", "vehicle": "golf_gte_p2", "pace": "accelerated"}


def _run(b: Backend, run_id: str) -> dict[str, Any]:
    run: dict[str, Any] = b.client.get(f"/api/runs/{run_id}", headers=b.viewer).json()
    return run


def test_real_worker_run_live_params_history_mdf_rerun(tmp_path: Path) -> None:
    zport = free_port()
    settings = make_settings(tmp_path, zport, rerun_enabled=True, rerun_save_rrd=True,
                             rerun_grpc_port=free_port(), rerun_web_port=free_port())
    with TestClient(create_app(settings)) as client:
        b = Backend(client, settings, zport)
        try:
            b.start_real_worker()
            b.upload_cycle("short8", short_cycle_csv(8))
            params = {p["name"]: p for p in
                      client.get(f"/api/benches/{B}/params", headers=b.viewer)
                      .json()["parameters"]}
            assert all(set(p) >= {"name", "type", "unit", "lo", "hi", "live", "group",
                                  "choices", "value"} for p in params.values())
            soc = params["soc_edrive_min"]
            assert soc["live"] and soc["lo"] is not None and soc["hi"] is not None
            inside = round(min(soc["hi"], max(soc["lo"], soc["value"] + 0.02)), 3)
            outside = soc["hi"] + 1.0
            frozen = next(n for n, p in params.items() if not p["live"])
            with client.websocket_connect(f"/api/benches/{B}/live", headers=b.viewer) as ws:
                # 8 s of model time at 2x: long enough to edit while it runs
                r = client.post(f"/api/benches/{B}/runs", headers=b.operator,
                                json={**RUN_ARGS, "speed_factor": 2.0})
                assert r.status_code == 201, r.text
                run_id = r.json()["id"]
                states: list[str] = []
                channels_seen: set[str] = set()
                edited = False
                deadline = time.monotonic() + 60.0
                while "finished" not in states:
                    assert time.monotonic() < deadline, f"states so far {states}"
                    frame = ws.receive_json()
                    st = frame["status"].get("state")
                    if frame["status"].get("run_id") == run_id and (not states
                                                                     or states[-1] != st):
                        states.append(st)
                    channels_seen |= set(frame["channels"])
                    if st == "running" and not edited:
                        edited = True
                        # the requested pace reaches every viewer in the status, not only
                        # the client that started the run
                        assert (frame["status"]["pace"], frame["status"]["speed_factor"]) \
                            == ("accelerated", 2.0), frame["status"]
                        r = client.patch(f"/api/benches/{B}/params", headers=b.operator,
                                         json={"values": {"soc_edrive_min": inside}})
                        assert r.status_code == 200, r.text
                        assert r.json()["accepted"] == {"soc_edrive_min": inside}
                        assert r.json()["run_id"] == run_id
                        # the worker's acknowledged old and new value
                        assert r.json()["changes"] == [{
                            "name": "soc_edrive_min", "old": soc["value"], "new": inside,
                            "unit": soc["unit"], "accepted": True, "reason": None}]
                        r = client.patch(f"/api/benches/{B}/params", headers=b.operator,
                                         json={"values": {"soc_edrive_min": outside}})
                        # a bad value is the caller's error (422), named with its range
                        assert r.status_code == 422, r.text
                        why = r.json()["detail"]["refused"]["soc_edrive_min"]
                        assert "above upper bound" in why, why
                        assert f"from {soc['lo']:g} to {soc['hi']:g}" in why, why
                        (ch,) = r.json()["detail"]["changes"]
                        assert (ch["old"], ch["new"], ch["accepted"]) == (inside, outside,
                                                                          False)
                        r = client.patch(f"/api/benches/{B}/params", headers=b.operator,
                                         json={"values": {frozen: params[frozen]["value"]}})
                        assert r.status_code == 409 and "frozen during a run" in r.text
                        r = client.patch(f"/api/benches/{B}/params", headers=b.operator,
                                         json={"values": {"no_such": 1}})
                        assert r.status_code == 422 and "no_such" in r.text
                        # another operator is locked out while the run holds the lock
                        r = client.patch(f"/api/benches/{B}/params", headers=b.operator2,
                                         json={"values": {"soc_edrive_min": inside}})
                        assert r.status_code == 409 and "locked by otto" in r.text
                        # the worker runs the uploaded file (the backend passes its path
                        # as cycle_file) and names the run's cycle as the spec does
                        assert frame["status"].get("cycle") == "short8"
                assert edited and "running" in states and states[-1] == "finished", states
                assert {"speed_mps", "speed_target_mps", "soc", "ice_torque_nm",
                        "em_torque_nm"} <= channels_seen
                # map ICE: the thermal channels are NaN in the telemetry and stay out of the
                # JSON frames (JSON has no NaN; the console shows a dash)
                assert not {"coolant_temp_k", "catalyst_temp_k"} & channels_seen
            run = wait_for(lambda: (d := _run(b, run_id))["status"] == "finished"
                           and d["has_recording"] and d, 15.0, "run finished in history")
            page = client.get("/api/runs", headers=b.viewer, params={"bench": B}).json()
            assert page["total"] == 1 and page["items"][0]["id"] == run_id
            kpis = run["results"]
            assert kpis["ice_source"] == "simulated" and kpis["duration_s"] == 8.0
            assert kpis["recording"]["rows"] == 8000 and kpis["fuel_kg"] >= 0
            # the trace is a triangle: 0.5 * 6 s * 30 km/h = 25 m (hand calculation)
            assert kpis["distance_km"] == pytest.approx(0.025, rel=0.05)
            assert 0.1 < kpis["soc_end"] < 0.95
            # audit: the accepted and the refused edit, both with this run
            trail = client.get(f"/api/benches/{B}/audit", headers=b.viewer).json()
            got = [(a["name"], a["old"], a["new"], a["accepted"], a["run_id"])
                   for a in reversed(trail)]
            assert got[:2] == [("soc_edrive_min", soc["value"], inside, True, run_id),
                               ("soc_edrive_min", inside, outside, False, run_id)]
            assert [(a[0], a[3]) for a in got[2:]] == [(frozen, False), ("no_such", False)]
            assert all(a["reason"] for a in trail if not a["accepted"])  # refusals say why
            assert all(a["username"] == "otto" for a in trail)  # olga's lockout: not audited
            assert "above upper bound" in got_reason(trail, outside)
            # the real worker's param events carry the structured edit, accepted and refused
            data = [e["data"] for e in run["events"] if e["kind"] == "param"]
            assert {"name": "soc_edrive_min", "old": soc["value"], "new": inside,
                    "unit": soc["unit"], "accepted": True, "reason": ""} in data, data
            refused_ev = [d for d in data if d and d["new"] == outside]
            assert len(refused_ev) == 1 and refused_ev[0]["old"] == inside
            assert not refused_ev[0]["accepted"]
            assert "above upper bound" in refused_ev[0]["reason"]
            assert any(d and d["name"] == frozen and not d["accepted"]
                       and "frozen" in d["reason"] for d in data), data
            # the MDF4 from the download, opened with asammdf
            r = client.get(f"/api/runs/{run_id}/recording.mf4", headers=b.viewer)
            assert r.status_code == 200
            dl = tmp_path / "dl.mf4"
            dl.write_bytes(r.content)
            with MDF(dl) as mdf:
                t_soc = mdf.get("soc").timestamps
                assert len(t_soc) >= 7900  # 8 s of model time at 1 kHz
                assert np.all(np.diff(t_soc) > 0)
                assert np.isclose(t_soc[-1] - t_soc[0], 8.0, atol=0.05)
                params_ev = [str(ev.comment) for ev in mdf.events if ev.name == "param"]
            # both edits are in the recording's own MDF4 event blocks
            assert any(f"soc_edrive_min {soc['value']!r} -> {inside!r}" in m
                       for m in params_ev), params_ev
            assert any(m.startswith(f"refused soc_edrive_min {inside!r} -> {outside!r}")
                       and "above upper bound" in m for m in params_ev), params_ev
            svc = client.app.state.services  # type: ignore[attr-defined]
            svc.bridge.flush()
            # telemetry is best effort on a loaded machine: batches the worker dropped (or
            # zenoh's DROP congestion control) are counted by the link as seq gaps
            missed = svc.link.benches()[B].telemetry_missed + svc.bridge.dropped
        finally:
            b.stop_workers()
    # Rerun: the viewer got the real worker's telemetry as an envelope of recorded samples;
    # a span lost on the way (counted as missed) is a gap, not a line
    live = settings.runs_dir / run_id / f"{run_id}.rrd"
    assert check_viewer_matches_recording(live, settings.runs_dir / run_id / "recording.mf4",
                                          run_id) > 1000
    t, soc_v = _series(live, "/soc/soc", run_id)
    assert np.all(np.diff(t) > 0), "model time must increase point by point"
    assert int(np.isnan(soc_v).sum()) <= missed
    assert np.all((soc_v[~np.isnan(soc_v)] > 10) & (soc_v[~np.isnan(soc_v)] < 95))  # in %


def got_reason(trail: list[dict[str, Any]], new: Any) -> str:
    """The reason of the (only) audit row that tried ``new``."""
    (row,) = [a for a in trail if a["new"] == new]
    return str(row["reason"])


def test_real_worker_killed_marks_run_aborted_within_2s(tmp_path: Path) -> None:
    zport = free_port()
    settings = make_settings(tmp_path, zport)
    with TestClient(create_app(settings)) as client:
        b = Backend(client, settings, zport)
        try:
            proc = b.start_real_worker()
            b.upload_cycle("short8", short_cycle_csv(8))
            r = client.post(f"/api/benches/{B}/pause", headers=b.operator)
            assert r.status_code == 409 and "cannot pause" in r.text  # the worker's reason
            run_id = client.post(f"/api/benches/{B}/runs", headers=b.operator,
                                 json={**RUN_ARGS, "speed_factor": 0.5}).json()["id"]
            wait_for(lambda: _run(b, run_id)["status"] == "running", 10.0, "running")
            r = client.post(f"/api/benches/{B}/stop", headers=b.operator2)
            assert r.status_code == 409 and "locked by otto" in r.text
            r = client.post(f"/api/benches/{B}/runs", headers=b.operator, json=RUN_ARGS)
            assert r.status_code == 409  # a run is active
            assert client.post(f"/api/benches/{B}/pause", headers=b.operator).status_code == 200
            wait_for(lambda: _run(b, run_id)["status"] == "paused", 5.0, "paused")
            assert client.post(f"/api/benches/{B}/resume",
                               headers=b.operator).status_code == 200
            wait_for(lambda: _run(b, run_id)["status"] == "running", 5.0, "running again")
            proc.kill()  # SIGKILL: no goodbye on zenoh
            t0 = time.monotonic()
            run = wait_for(lambda: (d := _run(b, run_id))["status"] == "aborted" and d, 2.0,
                           "run aborted within 2 s of SIGKILL")
            assert time.monotonic() - t0 <= 2.0
            assert run["status_reason"] == "worker lost"
            assert any(e["kind"] == "worker_lost" for e in run["events"])
            commands = [e["message"] for e in run["events"] if e["kind"] == "command"]
            assert commands[:3] == ["start by otto", "pause by otto", "resume by otto"]
            assert not b.bench(B)["alive"]
            r = client.post(f"/api/benches/{B}/stop", headers=b.operator)
            assert r.status_code == 409 and "offline" in r.text
        finally:
            b.stop_workers()


def test_real_worker_survives_backend_restart(tmp_path: Path) -> None:
    zport = free_port()
    settings = make_settings(tmp_path, zport)
    client_a = TestClient(create_app(settings))
    client_a.__enter__()
    b = Backend(client_a, settings, zport)
    try:
        b.start_real_worker()
        b.upload_cycle("short8", short_cycle_csv(8))
        run_id = client_a.post(f"/api/benches/{B}/runs", headers=b.operator,
                               json={**RUN_ARGS, "speed_factor": 2.0}).json()["id"]
        wait_for(lambda: b.bench(B)["status"].get("state") == "running", 10.0, "running")
        client_a.__exit__(None, None, None)  # backend gone mid-run
        proc = b.procs[-1]
        with TestClient(create_app(settings)) as client_b:
            r = client_b.post("/api/auth/login",
                              json={"username": "vera", "password": "secret-pass"})
            viewer = {"Authorization": f"Bearer {r.json()['token']}"}
            client_b.cookies.clear()
            run = wait_for(lambda: (d := client_b.get(f"/api/runs/{run_id}",
                                                      headers=viewer).json())
                           ["status"] == "finished" and d["has_recording"] and d, 30.0,
                           "restarted backend shows the run finished")
            assert proc.poll() is None, "the worker kept running"
            assert run["results"]["fuel_kg"] >= 0
            # a hung worker (socket open, no status) goes offline by status silence alone
            admin_ok = wait_for(lambda: client_b.get(f"/api/benches/{B}", headers=viewer)
                                .json().get("alive"), 10.0, "bench alive on backend B")
            assert admin_ok
            proc.send_signal(signal.SIGSTOP)
            try:
                wait_for(lambda: not client_b.get(f"/api/benches/{B}", headers=viewer)
                         .json()["alive"], 2.5, "hung worker offline")
            finally:
                proc.send_signal(signal.SIGCONT)
        with MDF(settings.runs_dir / run_id / "recording.mf4") as mdf:
            t_soc = mdf.get("soc").timestamps
            # complete: every 1 kHz sample of the 8 s cycle, none lost to the backend's death
            assert len(t_soc) >= 7990 and np.isclose(t_soc[-1] - t_soc[0], 8.0, atol=0.01)
            np.testing.assert_allclose(np.diff(t_soc), 1e-3, atol=1e-6)
    finally:
        b.stop_workers()
