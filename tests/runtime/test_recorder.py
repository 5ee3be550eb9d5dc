"""Recorder: lossless journal -> MDF4 round trip, overflow detection, torn-tail recovery,
the journal's removal once the MDF4 verifies (kept with the reason when it does not), state
channels' value-to-text conversions, and a real SIGKILL of a recording child process."""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np
import pytest
from asammdf import MDF

from realtime_worker.model.gearbox import ShiftPhase
from realtime_worker.model.hev_ecu import HevMode
from realtime_worker.model.simulation import state_names
from realtime_worker.runtime import mdf_export
from realtime_worker.runtime.mdf_export import (
    find_unfinalised,
    journal_to_mdf,
    metadata_from_comment,
    recover,
    recover_all,
)
from realtime_worker.runtime.recorder import (
    JOURNAL_NAME,
    MDF_NAME,
    JournalError,
    Recorder,
    open_journal,
    run_dir_for,
    write_run_json,
)

ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Ch:
    name: str
    unit: str


CHANS = [Ch("t_s", "s"), Ch("ice_speed_rad_s", "rad/s"), Ch("ice_torque_nm", "N.m"),
         Ch("soc", "1"), Ch("coolant_temp_k", "K")]


def wait_for(cond, timeout_s: float, what: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.005)


def row(k: int) -> tuple[float, ...]:
    return (k * 0.001, 100.0 + k, 50.0 - k * 0.01, 0.6 - k * 1e-6, 350.0)


def test_round_trip_to_mdf4(tmp_path: Path) -> None:
    run = run_dir_for(tmp_path, "run-001")
    rec = Recorder(run, CHANS, dt_s=0.001, metadata={"run_id": "run-001", "cycle": "wltc"},
                   block_rows=37, queue_rows=100_000)  # pushed faster than real time
    rec.start()
    n = 5003
    for k in range(n):
        assert rec.push(row(k))
        if k == 1000:
            rec.push_event(1.0, "mode", "hybrid -> ev")
        if k == 2500:
            rec.push_event(2.5, "alarm", "coolant_temp_k warn raised at 380")
    rec.request_flush()
    assert rec.wait_flushed(30)
    assert rec.stats.rows_written == n  # a flush covers every row pushed before it
    stats = rec.close()
    assert rec.ok and stats.rows_written == n
    rep = rec.finalise()
    assert rep.rows == n and rep.dropped_bytes == 0 and rep.events == 2
    assert rep.journal_kept == "" and not (run / JOURNAL_NAME).exists()  # verified: removed
    with MDF(run / MDF_NAME) as mdf:
        assert len(mdf.groups) == 1
        sig = mdf.get("ice_speed_rad_s")
        assert len(sig.samples) == n and sig.unit == "rad/s"
        np.testing.assert_array_equal(sig.samples, 100.0 + np.arange(n))
        d = np.diff(sig.timestamps)
        assert np.allclose(d, 0.001, rtol=0, atol=1e-12)  # no gaps, exact dt
        assert sig.timestamps[-1] == pytest.approx((n - 1) * 0.001)
        assert mdf.get("soc").unit == "1" and mdf.get("ice_torque_nm").unit == "N.m"
        evs = sorted((e.sync_base * e.sync_factor, e.name, e.comment) for e in mdf.events)
        assert evs[0] == (1.0, "mode", "hybrid -> ev")
        assert evs[1][1] == "alarm" and "coolant" in evs[1][2]
        meta = metadata_from_comment(mdf.header.comment)
        assert meta["cycle"] == "wltc" and meta["rows"] == n


def test_empty_run_still_readable(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "r", CHANS, dt_s=0.001)
    rec.start()
    rec.close()
    assert rec.finalise().rows == 0
    with MDF(tmp_path / "r" / MDF_NAME) as mdf:
        assert len(mdf.get("soc").samples) == 0


class BlockedFile:
    """A journal file whose writes block until released: a writer that cannot keep up."""

    def __init__(self, path: Path) -> None:
        self.f: BinaryIO = open(path, "ab", buffering=0)
        self.release = threading.Event()
        self.header_written = False

    def write(self, b: bytes) -> int:
        if self.header_written:
            assert self.release.wait(30), "test never released the writer"
        self.header_written = True
        return self.f.write(b)

    def fileno(self) -> int:
        return self.f.fileno()

    def close(self) -> None:
        self.f.close()


def _blocked_recorder(tmp_path: Path) -> tuple[Recorder, list[BlockedFile]]:
    """A started 200-row recorder whose journal writes block until ``files[0].release``."""
    files: list[BlockedFile] = []

    def factory(p: Path) -> BinaryIO:
        files.append(BlockedFile(p))
        return files[-1]  # type: ignore[return-value]

    rec = Recorder(tmp_path / "r", CHANS, dt_s=0.001, queue_rows=200, block_rows=10,
                   file_factory=factory)
    rec.start()
    return rec, files


def test_overflow_is_detected_never_silent(tmp_path: Path) -> None:
    rec, files = _blocked_recorder(tmp_path)
    accepted = 0
    for k in range(1000):
        if rec.push(row(k)):
            accepted += 1
        else:
            break
    assert rec.overflowed and not rec.ok
    assert not rec.push(row(999))  # stays refused: the recording ends where loss began
    files[0].release.set()
    stats = rec.close()
    assert stats.rows_written == accepted == stats.rows_pushed
    rep = rec.finalise()
    assert rep.rows == accepted  # every accepted row is in the file, contiguous


def test_wrong_row_length_faults_writer(tmp_path: Path) -> None:
    rec = Recorder(tmp_path / "r", CHANS, dt_s=0.001)
    rec.start()
    rec.push((1.0, 2.0))
    wait_for(lambda: rec.fault is not None, 10, "writer fault")
    assert "expected 5" in (rec.fault or "") and not rec.ok
    rec.close()


def _write_journal(tmp_path: Path, n: int) -> Path:
    rec = Recorder(tmp_path / "r", CHANS, dt_s=0.001, block_rows=100)
    rec.start()
    for k in range(n):
        rec.push(row(k))
    rec.close()
    return tmp_path / "r"


def test_recover_drops_only_torn_tail(tmp_path: Path) -> None:
    run = _write_journal(tmp_path, 1000)  # 10 blocks of 100 rows
    j = run / JOURNAL_NAME
    size = j.stat().st_size
    with open(j, "r+b") as f:
        f.truncate(size - 500)  # tear the last block
    assert find_unfinalised(tmp_path) == [run]  # checked before the bad one exists
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / JOURNAL_NAME).write_bytes(b"garbage")
    reports = recover_all(tmp_path)
    assert "bad magic" in str(reports[bad])
    rep = reports[run]
    assert not isinstance(rep, str)
    assert rep.rows == 900 and "short record payload" in rep.torn_reason
    assert rep.dropped_bytes > 0
    # what was left out stays on disk for inspection, and the report says why
    assert (run / JOURNAL_NAME).exists()
    assert rep.journal_kept.startswith(f"torn tail of {rep.dropped_bytes} bytes")
    with MDF(run / MDF_NAME) as mdf:
        assert len(mdf.get("soc").samples) == 900
    assert find_unfinalised(tmp_path) == [bad]


def test_recover_stops_at_bad_crc(tmp_path: Path) -> None:
    run = _write_journal(tmp_path, 1000)
    j = run / JOURNAL_NAME
    data = bytearray(j.read_bytes())
    data[-100] ^= 0xFF  # flip a bit in the last block's payload
    j.write_bytes(bytes(data))
    rep = recover(run)
    assert rep.rows == 900 and "CRC" in rep.torn_reason
    assert "CRC" in rep.journal_kept and j.exists()


def test_recover_of_an_intact_journal_removes_it(tmp_path: Path) -> None:
    """A worker that died between two records leaves an intact journal: recovered, verified,
    removed."""
    run = _write_journal(tmp_path, 1000)
    rep = recover(run)
    assert rep.rows == 1000 and rep.torn_reason == "" and rep.journal_kept == ""
    assert not (run / JOURNAL_NAME).exists() and find_unfinalised(tmp_path) == []
    with MDF(run / MDF_NAME) as mdf:
        np.testing.assert_array_equal(mdf.get("ice_speed_rad_s").samples,
                                      100.0 + np.arange(1000))


def _truncate(mdf_path: Path) -> None:
    with open(mdf_path, "r+b") as f:
        f.truncate(mdf_path.stat().st_size // 2)


def _drop_channel(mdf_path: Path) -> None:
    with MDF(mdf_path) as mdf:
        sigs = mdf.select([c.name for c in CHANS[1:]])
    _save(sigs, mdf_path)


def _save(sigs: list, mdf_path: Path) -> None:  # type: ignore[type-arg]
    out = MDF(version="4.10")
    out.append(sigs)
    out.save(mdf_path, overwrite=True)
    out.close()


def _change_last_value(mdf_path: Path) -> None:
    """Rewrites the file with the last ice_speed sample off by one."""
    with MDF(mdf_path) as mdf:
        sigs = mdf.select([c.name for c in CHANS])
    sigs[1].samples[-1] += 1.0
    _save(sigs, mdf_path)


# asammdf's MDF4.__del__ raises on an object whose opening failed (the truncated file)
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
@pytest.mark.parametrize(("fault", "reason"), [
    (_truncate, "does not read back"),
    (_drop_channel, "lacks channels ['t_s']"),
    (_change_last_value, "ice_speed_rad_s row 1199 is 1300.0, the journal's 1299.0"),
])
def test_journal_kept_when_the_mdf4_does_not_verify(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch,
                                                    fault, reason) -> None:  # type: ignore[no-untyped-def]
    """The MDF4 is damaged on disk between writing and verifying: the journal stays and the
    report names the difference; the journal still converts to a good MDF4."""
    real_verify = mdf_export.verify_mdf

    def damaged_then_verified(mdf_path: Path, j):  # type: ignore[no-untyped-def]
        fault(mdf_path)
        return real_verify(mdf_path, j)

    monkeypatch.setattr(mdf_export, "verify_mdf", damaged_then_verified)
    rec = Recorder(tmp_path / "r", CHANS, dt_s=0.001, block_rows=100, queue_rows=10_000)
    rec.start()
    for k in range(1200):
        assert rec.push(row(k))
    rec.close()
    rep = rec.finalise()
    assert rep.journal_kept.startswith("MDF4 not verified: ") and reason in rep.journal_kept
    assert (tmp_path / "r" / JOURNAL_NAME).exists()
    monkeypatch.undo()
    rep = journal_to_mdf(tmp_path / "r" / JOURNAL_NAME, tmp_path / "r" / "again.mf4")
    with MDF(tmp_path / "r" / "again.mf4") as mdf:
        assert rep.rows == 1200 and mdf.get("ice_speed_rad_s").samples[-1] == 1299.0


def test_journal_kept_when_it_misses_rows_the_writer_wrote(tmp_path: Path) -> None:
    run = _write_journal(tmp_path, 500)
    rep = mdf_export.finalise_journal(run, expected_rows=600)
    assert rep.journal_kept == "the journal holds 500 rows, the writer wrote 600"
    assert (run / JOURNAL_NAME).exists()


@dataclass(frozen=True)
class StateCh:
    name: str
    unit: str
    value_texts: tuple[tuple[int, str], ...] = ()


def test_state_channels_carry_value_to_text_conversions(tmp_path: Path) -> None:
    """MDF viewers show the model's state names (HevMode, ShiftPhase) for state channels; the
    stored values stay numbers (raw), and a recovered journal gets the same conversions."""
    chans = [StateCh("speed_mps", "m/s"), StateCh("hev_mode", "1", state_names(HevMode)),
             StateCh("shift_phase", "1", state_names(ShiftPhase))]
    modes = list(HevMode)
    for name in ("clean", "crashed"):
        rec = Recorder(tmp_path / name, chans, dt_s=0.001)
        rec.start()
        for k, m in enumerate(modes):
            assert rec.push((float(k), float(m.value), float(k % 5)))
        rec.close()
        rec.finalise() if name == "clean" else recover(tmp_path / name)
        with MDF(tmp_path / name / MDF_NAME) as mdf:
            shown = [bytes(b).decode() for b in mdf.get("hev_mode").samples]
            assert shown == [m.name.lower() for m in modes]
            assert shown[HevMode.ELECTRIC.value] == "electric"
            np.testing.assert_array_equal(mdf.get("hev_mode", raw=True).samples,
                                          [m.value for m in modes])
            assert bytes(mdf.get("shift_phase").samples[1]).decode() == "torque"
            assert mdf.get("speed_mps").conversion is None  # plain channels stay plain


def test_bad_header_is_a_clear_error(tmp_path: Path) -> None:
    p = tmp_path / "journal.bin"
    p.write_bytes(b"NOTAJOURNAL")
    with pytest.raises(JournalError, match="bad magic"):
        open_journal(p)


def test_bad_channel_sets_rejected(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="duplicate"):
        Recorder(tmp_path, [Ch("a", "1"), Ch("a", "1")], 0.001)
    with pytest.raises(ValueError, match="reserved"):
        Recorder(tmp_path, [Ch("time", "s")], 0.001)
    with pytest.raises(ValueError, match="at most 1 s"):
        Recorder(tmp_path, CHANS, 0.001, fsync_interval_s=2.0)


def test_run_json_atomic_and_run_id_checked(tmp_path: Path) -> None:
    p = write_run_json(tmp_path / "r1", {"run_id": "r1", "fuel_kg": 0.5})
    assert json.loads(p.read_text())["fuel_kg"] == 0.5
    assert [x.name for x in (tmp_path / "r1").iterdir()] == ["run.json"]
    with pytest.raises(ValueError, match="invalid run id"):
        run_dir_for(tmp_path, "../etc")


def test_sigkill_mid_run_loses_at_most_one_second(tmp_path: Path) -> None:
    run = tmp_path / "killed"
    progress = tmp_path / "progress"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    child = subprocess.Popen(
        [sys.executable, str(Path(__file__).with_name("_record_child.py")), str(run),
         str(progress)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        # ~2.5 s of 60-channel rows at 1 kHz is ~1.2 MB of journal
        wait_for(lambda: (run / JOURNAL_NAME).exists()
                 and (run / JOURNAL_NAME).stat().st_size > 1_200_000, 30, "journal growth")
        child.send_signal(signal.SIGKILL)
        child.wait(10)
        rows_at_kill = struct.unpack("<q", progress.read_bytes()[:8])[0]
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10)
    assert child.returncode == -signal.SIGKILL
    rep = recover(run)
    assert rows_at_kill - rep.rows <= 1000, (rows_at_kill, rep.rows)
    assert rep.rows > 2000 and rep.events >= 4
    with MDF(run / MDF_NAME) as mdf:
        t = mdf.get("t_s")
        assert len(t.samples) == rep.rows
        np.testing.assert_allclose(t.samples, np.arange(rep.rows) * 0.001, atol=1e-9)
        assert np.allclose(np.diff(t.timestamps), 0.001, rtol=0, atol=1e-12)


def test_journal_to_mdf_in_chunks(tmp_path: Path) -> None:
    run = _write_journal(tmp_path, 2500)
    rep = journal_to_mdf(run / JOURNAL_NAME, run / "x.mf4", chunk_rows=700)
    assert rep.rows == 2500
    with MDF(run / "x.mf4") as mdf:
        s = mdf.get("ice_speed_rad_s")
        np.testing.assert_array_equal(s.samples, 100.0 + np.arange(2500))


class SlowFile(BlockedFile):
    """Each block write takes ``delay_s``: a writer slower than the producer."""

    def __init__(self, path: Path, delay_s: float) -> None:
        super().__init__(path)
        self.delay_s = delay_s
        self.release.set()

    def write(self, b: bytes) -> int:
        if self.header_written:
            time.sleep(self.delay_s)
        return super().write(b)


def test_backpressure_waits_for_a_slow_writer_and_loses_nothing(tmp_path: Path) -> None:
    # 2000 rows pushed as fast as Python can into a 200-row queue; the writer needs ~2 ms per
    # 10-row block, so without waiting the queue overflows at once (see the test above).
    rec = Recorder(tmp_path / "r", CHANS, dt_s=0.001, queue_rows=200, block_rows=10,
                   file_factory=lambda p: SlowFile(p, 0.002))  # type: ignore[arg-type,return-value]
    rec.start()
    for k in range(2000):
        if rec.queued * 2 >= rec.queue_rows:
            assert rec.wait_room(rec.queue_rows // 4, timeout_s=10.0)
        assert rec.push(row(k)), f"row {k} refused"
    stats = rec.close()
    assert not rec.overflowed and rec.ok
    assert stats.waits > 0 and stats.wait_s > 0.0
    assert stats.rows_written == stats.rows_pushed == 2000
    assert stats.max_queue < rec.queue_rows
    assert rec.finalise().rows == 2000


def test_backpressure_gives_up_on_a_stuck_writer(tmp_path: Path) -> None:
    rec, files = _blocked_recorder(tmp_path)
    for k in range(150):
        assert rec.push(row(k))
    t0 = time.monotonic()
    assert not rec.wait_room(10, timeout_s=0.3)  # the writer is blocked: no room comes
    assert time.monotonic() - t0 >= 0.3
    files[0].release.set()
    assert rec.wait_room(0, timeout_s=10.0)  # released: it drains everything
    rec.close()
    assert rec.finalise().rows == 150


def test_mdf_start_time_is_the_run_start_not_the_finalise_time(tmp_path: Path) -> None:
    """The MDF4 header start time is when row 0 was recorded (asammdf's default is the time
    the MDF object is created, i.e. when the run is finalised, at its end)."""
    run = run_dir_for(tmp_path, "run-start")
    rec = Recorder(run, CHANS, dt_s=0.001, queue_rows=100_000)
    before_start = time.time()
    rec.start()
    after_start = time.time()
    for k in range(2000):
        assert rec.push(row(k))
    rec.close()
    before_finalise = time.time()
    assert before_finalise > after_start
    rec.finalise()
    with MDF(run / MDF_NAME) as mdf:
        start = mdf.header.start_time
    assert start.tzinfo is not None  # an absolute time (UTC offset stored), not local
    assert before_start - 1e-6 <= start.timestamp() <= after_start + 1e-6


def test_mdf_start_time_of_an_old_journal_comes_from_the_run_metadata(tmp_path: Path) -> None:
    """Journals written before `start_wall_s` existed: the worker's `started_wall_s`."""
    run = run_dir_for(tmp_path, "run-old")
    rec = Recorder(run, CHANS, dt_s=0.001, metadata={"started_wall_s": 1_800_000_000.25})
    rec.start()
    rec.close()
    path = run / JOURNAL_NAME
    data = path.read_bytes()
    n, _ = struct.unpack("<II", data[8:16])
    header = json.loads(data[16:16 + n])
    del header["start_wall_s"]
    js = json.dumps(header).encode()
    path.write_bytes(data[:8] + struct.pack("<II", len(js), zlib.crc32(js)) + js
                     + data[16 + n:])
    journal_to_mdf(path, run / MDF_NAME)
    with MDF(run / MDF_NAME) as mdf:
        assert mdf.header.start_time.timestamp() == pytest.approx(1_800_000_000.25, abs=1e-6)


def test_a_journal_next_to_an_unverified_recording_is_recovered_and_removed(
        tmp_path: Path) -> None:
    """The worker died while verifying: recording.mf4 written, journal still there, run.json
    still "running". The next start finalises it again; verified, the journal goes."""
    run = _write_journal(tmp_path, 1000)
    journal_to_mdf(run / JOURNAL_NAME, run / MDF_NAME)  # leaves the journal
    (run / "run.json").write_text(json.dumps({"run_id": "r", "state": "running"}))
    assert find_unfinalised(tmp_path) == [run]
    rep = recover_all(tmp_path)[run]
    assert not isinstance(rep, str) and rep.journal_kept == "" and rep.rows == 1000
    assert not (run / JOURNAL_NAME).exists()
    # a journal kept on purpose (run.json terminal) is left alone
    kept = _write_journal(tmp_path / "k", 10)
    journal_to_mdf(kept / JOURNAL_NAME, kept / MDF_NAME)
    (kept / "run.json").write_text(json.dumps({"state": "aborted"}))
    assert find_unfinalised(tmp_path / "k") == []
