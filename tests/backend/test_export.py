"""CSV export of a real MDF4 recording (written by the worker's Recorder): one time column,
units in the header row (`name [unit]`), readable by pandas as is, no float noise, the same
sample count and first/last rows as the MDF4."""

from __future__ import annotations

import io
import re
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd
from asammdf import MDF

from backend.repos import Run, RunStatus
from backend.routers.runs import CSV_FLOAT_FORMAT
from realtime_worker.contract import RunSpec
from realtime_worker.model.hev_ecu import HevMode
from realtime_worker.model.simulation import state_names
from realtime_worker.runtime.recorder import Recorder, run_dir_for
from tests.backend.conftest import Backend


@dataclass(frozen=True)
class Ch:
    name: str
    unit: str


def _recorded_run(backend: Backend, run_id: str, n: int) -> None:
    run_dir = run_dir_for(backend.settings.runs_dir, run_id)
    rec = Recorder(run_dir, [Ch("time_s", "s"), Ch("speed_mps", "m/s"), Ch("soc", "1"),
                             Ch("ice_torque_nm", "N*m")], dt_s=0.001, queue_rows=10 * n)
    rec.start()
    for k in range(n):
        assert rec.push((k * 0.001, 0.01 * k, 0.6, 20.0 + k))
    rec.close()
    rec.finalise()
    now = time.time()
    backend.client.app.state.services.repo.add_run(Run(
        id=run_id, bench="b1", spec=RunSpec(cycle="nedc", vehicle="v", pace="offline"),
        status=RunStatus.finished, status_reason=None, started_by="otto",
        started_at=now, ended_at=now, results=None, recording_path=None))


def test_csv_export_has_one_time_column_and_units(backend: Backend) -> None:
    _recorded_run(backend, "run-csv", 1500)
    folder = backend.settings.runs_dir / "run-csv"
    (folder / "export.csv").write_text("time_s,time_s,speed_mps\n0,0,0\n")  # an old export
    r = backend.client.get("/api/runs/run-csv/export.csv", headers=backend.viewer)
    assert r.status_code == 200, r.text
    assert r.text.splitlines()[0] == "time_s [s],speed_mps [m/s],soc [1],ice_torque_nm [N*m]"
    frame = pd.read_csv(io.StringIO(r.text))
    assert len(frame) == 1500
    np.testing.assert_allclose(frame["time_s [s]"], np.arange(1500) * 0.001, atol=1e-12)
    np.testing.assert_allclose(frame["speed_mps [m/s]"], np.arange(1500) * 0.01)
    np.testing.assert_allclose(frame["ice_torque_nm [N*m]"], 20.0 + np.arange(1500))


@dataclass(frozen=True)
class StateCh:
    name: str
    unit: str
    value_texts: tuple[tuple[int, str], ...] = ()


def test_csv_has_no_float_noise_and_matches_the_recording(backend: Backend) -> None:
    """Values are written with the digits they have (32.349, not 32.349000000000004); the CSV
    has the MDF4's sample count, and its first and last rows are the MDF4's (to the 15
    significant digits a float64 keeps through text); state channels stay numbers."""
    run_id, n = "run-noise", 1200
    run_dir = run_dir_for(backend.settings.runs_dir, run_id)
    rec = Recorder(run_dir, [StateCh("time_s", "s"), StateCh("speed_mps", "m/s"),
                             StateCh("fuel_mass_kg", "kg"),
                             StateCh("hev_mode", "1", state_names(HevMode))],
                   dt_s=0.001, queue_rows=10 * n)
    rec.start()
    for k in range(n):  # k * 0.1 and 32.349 + k * 1e-3 carry binary round-off in digit 17
        assert rec.push((k * 0.001, 32.349 + k * 1e-3 if k else 32.349000000000004,
                         k * 0.1 * 1e-4, float(k % 8)))
    rec.close()
    rec.finalise()
    now = time.time()
    backend.client.app.state.services.repo.add_run(Run(
        id=run_id, bench="b1", spec=RunSpec(cycle="nedc", vehicle="v", pace="offline"),
        status=RunStatus.finished, status_reason=None, started_by="otto",
        started_at=now, ended_at=now, results=None, recording_path=None))
    r = backend.client.get(f"/api/runs/{run_id}/export.csv", headers=backend.viewer)
    assert r.status_code == 200, r.text
    lines = r.text.splitlines()
    assert lines[1] == "0,32.349,0,0"
    assert "0.30000000000000004" not in r.text and "32.349000000000004" not in r.text
    digits = [len(re.sub(r"[-.]|e.*$", "", cell).lstrip("0"))
              for line in lines[1:] for cell in line.split(",")]
    assert max(digits) <= 15
    frame = pd.read_csv(io.StringIO(r.text))
    with MDF(run_dir / "recording.mf4") as mdf:
        sigs = mdf.select(["speed_mps", "fuel_mass_kg", "hev_mode"], raw=True)
    assert len(frame) == len(sigs[0].samples) == n
    for at in (0, n - 1):
        assert frame["time_s [s]"][at] == float(CSV_FLOAT_FORMAT % sigs[0].timestamps[at])
        for col, sig in zip(frame.columns[1:], sigs, strict=True):
            assert frame[col][at] == float(CSV_FLOAT_FORMAT % sig.samples[at]), (col, at)
    assert frame["hev_mode [1]"].tolist()[:8] == [float(m) for m in range(8)]
