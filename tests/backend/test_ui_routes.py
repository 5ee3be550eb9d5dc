"""Routes added for the browser console: static frontend at /, cycle traces, viewer URL,
alarm acknowledgement (stored and pushed to live clients)."""

from __future__ import annotations

import csv

from backend.routers.ui import _EXTERNAL_LINK, VIEWER_CSP
from tests.backend.conftest import REPO, Backend


def test_frontend_served_at_root(backend: Backend) -> None:
    r = backend.client.get("/")
    assert r.status_code == 200 and "<title>hevbench" in r.text
    assert backend.client.get("/js/app.js").status_code == 200
    assert backend.client.get("/api/health").json()["status"] == "ok"  # API still first


def test_cycle_trace_reduced_keeps_peak(backend: Backend) -> None:
    r = backend.client.get("/api/cycles/nedc/trace", params={"points": 100},
                           headers=backend.viewer)
    assert r.status_code == 200, r.text
    body = r.json()
    assert 50 <= len(body["time_s"]) <= 101 and len(body["time_s"]) == len(body["speed_kmh"])
    with (REPO / "cycles" / "nedc.csv").open() as fh:
        rows = [r for r in csv.reader(fh)][1:]
    v_max = max(float(r[1]) for r in rows)
    assert max(body["speed_kmh"]) == v_max  # NEDC's 120 km/h peak survives the reduction
    assert backend.client.get("/api/cycles/nedc/trace").status_code == 401
    assert backend.client.get("/api/cycles/nope/trace",
                              headers=backend.viewer).status_code == 404


def test_uploaded_cycle_trace(backend: Backend) -> None:
    text = "time_s,speed_kmh\n0,0\n1,10\n2,15\n3,10\n4,0\n"
    r = backend.client.post("/api/cycles", headers=backend.operator, data={"name": "mine"},
                            files={"file": ("mine.csv", text, "text/csv")})
    assert r.status_code == 201, r.text
    body = backend.client.get("/api/cycles/mine/trace", headers=backend.viewer).json()
    assert body["time_s"] == [0, 1, 2, 3, 4] and body["speed_kmh"] == [0, 10, 15, 10, 0]


def test_viewer_url(backend: Backend) -> None:
    body = backend.client.get("/api/viewer", headers=backend.viewer).json()
    assert body == {"enabled": False, "web_url": None}  # rerun off here


def test_alarm_ack_recorded_and_live(backend: Backend) -> None:
    backend.start_worker()
    r = backend.client.post("/api/benches/b1/alarms/ack", headers=backend.viewer,
                            json={"name": "overtemp"})
    assert r.status_code == 403
    r = backend.client.post("/api/benches/b1/alarms/ack", headers=backend.operator,
                            json={"name": "overtemp"})
    assert r.status_code == 200 and "otto" in r.json()["message"]
    with backend.client.websocket_connect("/api/benches/b1/live",
                                          headers=backend.viewer) as ws:
        for _ in range(20):
            frame = ws.receive_json()
            acks = [e for e in frame["events"] if e["kind"] == "ack"]
            if acks:
                assert acks[0]["name"] == "overtemp" and acks[0]["by"] == "otto"
                break
        else:
            raise AssertionError("no ack event on the live socket")


def test_viewer_relay_locks_the_viewer_to_local_hosts(backend: Backend) -> None:
    # its stream comes through the backend too (routers/rerun_proxy.py): this origin only
    assert "connect-src 'self';" in VIEWER_CSP and "default-src 'self'" in VIEWER_CSP
    html = (b'<head><link rel="stylesheet" href="https://fonts.example.org/css?f=Inter">'
            b'<link rel="icon" href="./favicon.svg"></head>')
    assert _EXTERNAL_LINK.sub(b"", html) == b'<head><link rel="icon" href="./favicon.svg"></head>'
    # Rerun off in this fixture: the relay says so; anonymous callers get 401.
    assert backend.client.get("/api/viewer/web/index.html").status_code == 401
    r = backend.client.get("/api/viewer/web/index.html", headers=backend.viewer)
    assert r.status_code == 404 and "disabled" in r.text
