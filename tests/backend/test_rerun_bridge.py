"""Rerun bridge: the rerun process on loopback, the viewer's envelope of the telemetry (exact
recorded samples, operator units, in model-time order), layout by the run's channels, replay."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from rerun.chunk import RrdReader

from backend.app import create_app
from tests.backend.conftest import Backend, free_port, make_settings, wait_for

pytestmark = pytest.mark.timeout(90)


def _series(rrd: Path, entity: str, recording_id: str) -> tuple[np.ndarray, np.ndarray]:
    """(model time s, value) of one plotted entity as the viewer got it."""
    reader = RrdReader(rrd)
    store = next(s for s in reader.recordings() if s.recording_id == recording_id)
    times, values = [], []
    for chunk in reader.stream(store=store):
        if chunk.entity_path != entity or "model_time" not in chunk.timeline_names:
            continue
        batch = chunk.to_record_batch()
        times.append(batch.column("model_time").cast("int64").to_numpy())
        values.extend(v[0] for v in batch.column("Scalars:scalars").to_pylist())
    if not times:
        return np.zeros(0), np.zeros(0)
    t, v = np.concatenate(times) * 1e-9, np.array(values, dtype=np.float64)
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def test_bridge_logs_telemetry_in_order_and_replays(tmp_path: Path) -> None:
    zport = free_port()
    settings = make_settings(tmp_path, zport, rerun_enabled=True, rerun_save_rrd=True,
                             rerun_grpc_port=free_port(), rerun_web_port=free_port())
    with TestClient(create_app(settings)) as client:
        b = Backend(client, settings, zport)
        try:
            svc = client.app.state.services  # type: ignore[attr-defined]
            pid = svc.bridge.server.proc.pid
            listening = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True).stdout
            mine = [line for line in listening.splitlines() if f"pid={pid}," in line]
            assert len(mine) == 2 and all("127.0.0.1:" in line.split()[3] for line in mine)
            analytics = svc.bridge.server.config_home / "rerun" / "analytics.json"
            assert json.loads(analytics.read_text())["analytics_enabled"] is False
            b.start_worker(cycle_s=1.0)
            run_id = client.post("/api/benches/b1/runs", headers=b.operator,
                                 json={"cycle": "nedc"}).json()["id"]
            wait_for(lambda: (d := client.get(f"/api/runs/{run_id}", headers=b.viewer)
                              .json())["status"] == "finished" and d["has_recording"], 10.0,
                     "finished and copied from the worker")
            assert client.get(f"/api/runs/{run_id}/replay.rrd",
                              headers=b.viewer).status_code == 404  # not converted yet
            r = client.post(f"/api/runs/{run_id}/replay", headers=b.viewer)
            assert r.status_code == 200, r.text
            replay = settings.runs_dir / run_id / f"{run_id}-replay.rrd"
            assert replay.exists() and replay.stat().st_size > 10_000
            got = client.get(f"/api/runs/{run_id}/replay.rrd", headers=b.viewer)
            assert got.status_code == 200 and got.content == replay.read_bytes()
            assert client.get(f"/api/runs/{run_id}/replay.rrd").status_code == 401
            # The viewer fetches without the session: the signed link opens this file only.
            link = r.json()["rrd_url"]
            client.cookies.clear()
            got = client.get(link)
            assert got.status_code == 200 and got.content == replay.read_bytes()
            token = link.split("token=", 1)[1]
            expires, mac = token.split(".")
            for bad in (f"{expires}.{mac[:-4]}0000", f"{int(expires) + 60}.{mac}", "x", ""):
                assert client.get(f"/api/runs/{run_id}/replay.rrd",
                                  params={"token": bad}).status_code == 403, bad
            other = svc.links.sign("replay:other-run", 60)
            assert client.get(f"/api/runs/{run_id}/replay.rrd",
                              params={"token": other}).status_code == 403
            expired = svc.links.sign(f"replay:{run_id}", 60, now=0.0)
            assert client.get(f"/api/runs/{run_id}/replay.rrd",
                              params={"token": expired}).status_code == 403
            svc.bridge.flush()
            assert svc.bridge.dropped == 0
        finally:
            b.stop_workers()
    live = settings.runs_dir / run_id / f"{run_id}.rrd"
    t, soc = _series(live, "/soc/soc", run_id)
    assert len(t) >= 45  # ~1 s of model time, <= 2 points per 20 ms bin
    assert np.all(np.diff(t) > 0), "model time must increase point by point"
    assert np.all(np.diff(np.floor(t / 0.02 + 1e-6)) >= 0)
    assert np.max(np.bincount(np.floor(t / 0.02 + 1e-6).astype(int))) <= 2
    np.testing.assert_allclose(t / 1e-3, np.round(t / 1e-3), atol=1e-6)  # recorded samples
    assert np.all(np.diff(soc) <= 0) and 1 < soc[0] <= 100  # discharging, in %
    # the double's ICE torque is 100 + 50 sin(t), EM 40 cos(t): at the points' own times
    t_ice, ice = _series(live, "/torque/ice", run_id)
    np.testing.assert_allclose(ice, 100 + 50 * np.sin(t_ice), atol=1e-3)
    t_em, em = _series(live, "/torque/em", run_id)
    np.testing.assert_allclose(em, 40 * np.cos(t_em), atol=1e-3)
    # the replay carries the same envelope from the MDF4 file
    t_rep, soc_rep = _series(replay, "/soc/soc", f"{run_id}-replay")
    assert len(t_rep) >= 45 and np.all(np.diff(t_rep) > 0)
    assert RrdReader(live).blueprints(), "the layout travels with the recording"


def test_envelope_keeps_every_bins_extremes_at_their_time() -> None:
    """Per 20 ms bin and channel: the recorded rows of the minimum and the maximum, so a
    one-sample spike is drawn; NaN rows (a channel the ICE model lacks) never are."""
    from backend.rerun_bridge import envelope

    t = np.arange(1000) * 1e-3
    v = np.column_stack([np.sin(7 * t), np.full(1000, np.nan), np.zeros(1000)])
    v[437, 0] = 9.0  # a spike
    v[438, 2] = -3.0
    rows = envelope(t, v)
    assert 437 in rows[0] and 438 in rows[2] and rows[1].size == 0
    bins = np.floor(t / 0.02 + 1e-6).astype(int)
    for j in (0, 2):
        assert np.max(np.bincount(bins[rows[j]])) <= 2
        for b in range(50):
            inside = rows[j][bins[rows[j]] == b]
            seg = v[bins == b, j]
            assert v[inside, j].min() == seg.min() and v[inside, j].max() == seg.max()


def test_views_follow_the_runs_channels_in_operator_units(tmp_path: Path) -> None:
    """Thermal channels (K) go to /engine_temps in degC; a run whose temperatures are NaN (map
    ICE) sends none, and its layout has no temperature view; speed in km/h, power in kW;
    a span of lost telemetry ends the line (NaN) instead of bridging it."""
    import rerun as rr

    from backend.rerun_bridge import LiveStream, RerunBridge, log_envelope

    out = tmp_path / "temps.rrd"
    rec = rr.RecordingStream("hevbench", recording_id="temps")
    rec.set_sinks(rr.FileSink(str(out)))
    names = ("speed_mps", "battery_power_w", "coolant_temp_k")
    t_s = np.arange(100) * 1e-3
    values = np.column_stack([np.full(100, 10.0), np.full(100, 2500.0), 293.15 + t_s])
    got = log_envelope(rec, names, t_s, values)
    assert got == {"/speed/actual", "/battery_power/power", "/engine_temps/coolant"}
    rec.flush()
    rec.disconnect()
    _, temp = _series(out, "/engine_temps/coolant", "temps")
    np.testing.assert_allclose(temp[[0, -1]], [20.0, 20.099], atol=1e-6)
    _, kmh = _series(out, "/speed/actual", "temps")
    _, kw = _series(out, "/battery_power/power", "temps")
    assert np.all(kmh == 36.0) and np.all(kw == 2.5)

    settings = make_settings(tmp_path, free_port(), rerun_enabled=True)
    bridge = RerunBridge(settings, start_server=False, save_rrd=False)
    sent: list[tuple[str, str, float]] = []
    bridge.on_sent = lambda *a: sent.append(a)
    out2 = tmp_path / "map.rrd"
    rec2 = rr.RecordingStream("hevbench", recording_id="map")
    rec2.set_sinks(rr.FileSink(str(out2)))
    live = bridge._streams["b1"] = LiveStream("b1", "map", rec2)

    class Batch:
        def __init__(self, t0: float, values: np.ndarray) -> None:
            self.run_id, self.t0_s, self.dt_s, self.values = "map", t0, 1e-3, values

    rows = np.column_stack([np.full(20, 5.0), np.full(20, 100.0), np.full(20, np.nan)])
    bridge._log_batch("b1", names, Batch(0.0, rows))
    bridge._log_batch("b1", names, Batch(0.1, rows))  # 80 ms of telemetry lost
    bridge._send(live, final=True)
    rec2.flush()
    rec2.disconnect()
    assert live.layout == frozenset({"/speed/actual", "/battery_power/power"})
    assert sent[-1][:2] == ("b1", "map") and sent[-1][2] == pytest.approx(0.119)
    t, kmh = _series(out2, "/speed/actual", "map")
    gap = np.flatnonzero(np.isnan(kmh))
    assert gap.size == 1 and abs(t[gap[0]] - 0.020) < 1e-9, (t, kmh)
    assert np.all(kmh[~np.isnan(kmh)] == 18.0)
    assert _series(out2, "/engine_temps/coolant", "map")[0].size == 0
