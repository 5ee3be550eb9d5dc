"""The CSV exports are written and sent a chunk at a time: the full-rate file is
byte-identical to the whole-recording conversion it replaced (several chunks here), and the
decimated one too. Memory per recorded second: benchmarks/backend_csv_export_memory.py."""

from __future__ import annotations

import io
import time
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pytest
from asammdf import MDF

from backend.repos import Run, RunStatus
from backend.routers import runs
from realtime_worker.contract import RunSpec
from realtime_worker.runtime.recorder import Recorder, run_dir_for
from tests.backend.conftest import Backend, backend  # noqa: F401

pytestmark = pytest.mark.timeout(300)
ROWS = 120_000


@dataclass(frozen=True)
class Ch:
    name: str
    unit: str
    value_texts: tuple[tuple[int, str], ...] = ()


def _recorded_run(b: Backend, run_id: str) -> Path:
    run_dir = run_dir_for(b.settings.runs_dir, run_id)
    rec = Recorder(run_dir, [Ch("time_s", "s"), Ch("speed_mps", "m/s"), Ch("soc", "1"),
                             Ch("gear", "1", ((1, "first"), (2, "second")))],
                   dt_s=0.001, queue_rows=ROWS + 10)
    rec.start()
    for k in range(ROWS):
        assert rec.push((k * 0.001, 32.349 + k * 1e-3, 0.6 - 1e-7 * k, float(1 + k % 2)))
    rec.close()
    rec.finalise()
    now = time.time()
    b.client.app.state.services.repo.add_run(Run(
        id=run_id, bench="b1", spec=RunSpec(cycle="nedc", vehicle="v", pace="offline"),
        status=RunStatus.finished, status_reason=None, started_by="otto",
        started_at=now, ended_at=now, results=None, recording_path=None))
    return run_dir / "recording.mf4"


def _whole(mf4: Path) -> bytes:
    """The conversion of the whole recording at once, as the export did it before."""
    with MDF(mf4) as mdf:
        units = {ch.name: ch.unit for group in mdf.groups for ch in group.channels}
        frame = mdf.to_dataframe(time_as_date=False, raw=True)
    frame = frame.drop(columns=[runs.TIME_COLUMN])
    frame.columns = [f"{c} [{units[c]}]" if units.get(c) else str(c) for c in frame.columns]
    return frame.to_csv(index_label="time_s [s]",
                        float_format=runs.CSV_FLOAT_FORMAT).encode()  # type: ignore[union-attr]


def test_full_rate_csv_is_written_in_chunks_and_identical(
        backend: Backend, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: F811
    mf4 = _recorded_run(backend, "run-stream")
    monkeypatch.setattr(runs, "CSV_CHUNK_VALUES", 100_000)  # 33,333 rows: four chunks
    r = backend.client.get("/api/runs/run-stream/export.csv", headers=backend.viewer)
    assert r.status_code == 200, r.text
    assert r.content == _whole(mf4)
    assert len(r.content.splitlines()) == ROWS + 1


def test_decimated_csv_is_streamed_and_identical(
        backend: Backend, monkeypatch: pytest.MonkeyPatch) -> None:  # noqa: F811
    _recorded_run(backend, "run-dec")
    monkeypatch.setattr(runs, "CSV_CHUNK_VALUES", 21)  # 7 rows of 3 channels
    r = backend.client.get("/api/runs/run-dec/export.csv", params={"rate_hz": 1.0},
                           headers=backend.viewer)
    assert r.status_code == 200, r.text
    assert r.headers["content-disposition"] == 'attachment; filename="run-dec-1hz.csv"'
    frame = pd.read_csv(io.BytesIO(r.content))
    assert len(frame) == ROWS // 1000 and list(frame.columns)[0] == "time_s [s]"
    mean = frame["speed_mps [m/s]"].to_numpy()
    assert mean[0] == pytest.approx(32.349 + 0.4995)
    one_block = frame.set_index("time_s [s]").to_csv(float_format=runs.CSV_FLOAT_FORMAT)
    assert r.text == one_block
