"""Files named by a request: a forged run id in the live stream writes no .rrd file outside
data/runs (real backend with its Rerun process and RERUN_SAVE_RRD), and a refused cycle or FMU
mapping file is described without quoting its content (here /etc/passwd-like secrets)."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from realtime_worker.io.cycle_files import CycleFileError, load_cycle, load_cycle_csv
from realtime_worker.io.fmu_ice import load_mapping
from tests.backend.conftest import Backend, make_settings
from tests.helpers import free_port, wait_for

pytestmark = pytest.mark.timeout(120)
SECRET = "root:x:0:0:hunter2-secret:/root:/bin/bash"


def test_forged_run_id_writes_no_rrd_outside_the_runs_folder(tmp_path: Path) -> None:
    zport = free_port()
    settings = make_settings(tmp_path / "site", zport, rerun_enabled=True, rerun_save_rrd=True,
                             rerun_grpc_port=free_port(), rerun_web_port=free_port())
    with TestClient(create_app(settings)) as client:
        Backend(client, settings, zport)
        bridge = client.app.state.services.bridge  # type: ignore[attr-defined]
        absolute = tmp_path / "abs-escape"  # outside the runs folder, this test's own
        forged = ["../../escaped", "../escaped2", str(absolute), ".hidden"]
        for run_id in forged:
            bridge.on_status("b1", {"run_id": run_id, "state": "running", "t_s": 1.0})
            bridge.on_event("b1", {"run_id": run_id, "kind": "alarm", "severity": "critical",
                                   "message": "forged", "t_s": 1.0})
        good = "b1-20261220T000000-abcdef"
        bridge.on_status("b1", {"run_id": good, "state": "running", "t_s": 1.0})
        rrd = settings.runs_dir / good / f"{good}.rrd"
        wait_for(rrd.exists, 30.0, "the valid run's .rrd")  # the queue is handled in order
        bridge.on_status("b1", {"run_id": good, "state": "finished", "t_s": 2.0})
    runs = settings.runs_dir.resolve()
    outside = [p for p in tmp_path.rglob("*") if "escape" in p.name or p.suffix == ".rrd"
               and not p.resolve().is_relative_to(runs)]
    assert outside == [], outside
    assert not absolute.exists() and not absolute.with_suffix(".rrd").exists()
    assert [p.name for p in settings.runs_dir.iterdir()] == [good]


def test_refused_files_are_not_quoted(tmp_path: Path) -> None:
    secret = tmp_path / "passwd"
    secret.write_text(f"{SECRET}\ndaemon:x:1:1:daemon:/usr/sbin:/usr/sbin/nologin\n")
    table = tmp_path / "table.csv"
    table.write_text("time_s,speed_kmh,api_key\n0,0,sk-123\n1,hunter2,sk-456\n")
    cells = tmp_path / "cells.csv"
    cells.write_text("time_s,speed_kmh\n0,0\n1,hunter2-secret\n")
    refused: list[str] = []
    for load in (lambda: load_mapping(secret), lambda: load_cycle(secret),
                 lambda: load_cycle(table), lambda: load_cycle(cells)):
        with pytest.raises(ValueError) as err:
            load()
        refused.append(str(err.value))
    for text in refused:
        assert "hunter2" not in text and "root:x" not in text and "api_key" not in text, text
        assert "sk-" not in text and "daemon" not in text, text
    assert str(secret) in refused[0] and "Input should be a valid dictionary" in refused[0]
    assert "line 1: missing column(s) time_s, speed_kmh in header;" in refused[1]
    assert "1 unknown column(s) in header" in refused[2]
    assert "line 3: speed_kmh: the value is not a number" in refused[3]
    # CSV given as text (an upload: the sender's own content) is still quoted
    with pytest.raises(CycleFileError, match="'hunter2-secret' is not a number"):
        load_cycle_csv(cells.read_text())


def test_mapping_yaml_errors_name_the_place_not_the_line(tmp_path: Path) -> None:
    bad = tmp_path / "mapping.yaml"
    bad.write_text("inputs: {speed: hunter2-secret\noutputs: [\n")
    with pytest.raises(ValueError) as err:
        load_mapping(bad)
    assert "hunter2" not in str(err.value) and "not valid YAML at line" in str(err.value)
