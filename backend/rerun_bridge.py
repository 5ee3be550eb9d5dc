"""Rerun bridge: the Rerun server + web viewer as its own process, and the backend as its client.

Boundary: the only backend module that imports rerun. `RerunServer` starts the `rerun` command
that ships with rerun-sdk, bound to the configured loopback address (never `rr.serve_grpc` /
`rr.serve_web_viewer`, which listen on all interfaces), with a server memory limit (the
history kept for late viewers) and analytics disabled through a config directory private to
this process. `RerunBridge` logs telemetry with `send_columns`: one entity per channel under
its plot's path, in operator units, on a duration timeline of model time, one recording per
run (recording_id = run_id). Telemetry reaches it through a bounded queue drained by one
thread (full queue: drop and count), so a slow Rerun never stalls the zenoh threads.

The viewer gets a stream fit for eyes, not the 1 kHz recording (that is the MDF4's): per
channel and `BIN_S` of model time, the samples holding the bin's minimum and maximum, at their
own model time and with their recorded value (`envelope`). A spike is never hidden and no
value is drawn that was not recorded; a span the telemetry lost is drawn as a gap (a NaN
point), not bridged by a line. The Rerun server is restarted when a run starts (while no other
bench streams), so its buffer, and a viewer that connects late, hold the current run only.
"""

from __future__ import annotations

import logging
import math
import os
import queue
import shutil
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from backend.procs import die_with_parent
from backend.settings import Settings
from realtime_worker.contract.ids import RUN_ID_RE

log = logging.getLogger(__name__)

TIMELINE = "model_time"
APP_ID = "hevbench"


@dataclass(frozen=True, slots=True)
class Plotted:
    """A telemetry channel as the viewer shows it: `value * scale + offset` in `unit`."""

    channel: str
    entity: str
    label: str
    scale: float = 1.0
    offset: float = 0.0


RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)
ZERO_C_K = 273.15
# (view origin, view title, its channels); views with no channel in a run are left out.
VIEWS: tuple[tuple[str, str, tuple[Plotted, ...]], ...] = (
    ("/speed", "Speed target vs actual (km/h)", (
        Plotted("speed_target_mps", "/speed/target", "target", 3.6),
        Plotted("speed_mps", "/speed/actual", "actual", 3.6))),
    ("/soc", "SOC (%)", (Plotted("soc", "/soc/soc", "SOC", 100.0),)),
    # the power split's and series' generator MG1 as well (NaN, so no line, elsewhere; their
    # traction machine MG2 is the "EM")
    ("/torque", "ICE / EM torque (N·m)", (
        Plotted("ice_torque_nm", "/torque/ice", "ICE"),
        Plotted("em_torque_nm", "/torque/em", "EM"),
        Plotted("mg1_torque_nm", "/torque/mg1", "MG1"))),
    ("/rpm", "ICE / EM speed (rpm)", (
        Plotted("ice_speed_rad_s", "/rpm/ice", "ICE", RPM_PER_RAD_S),
        Plotted("em_speed_rad_s", "/rpm/em", "EM", RPM_PER_RAD_S),
        Plotted("mg1_speed_rad_s", "/rpm/mg1", "MG1", RPM_PER_RAD_S))),
    ("/gear", "Gear", (Plotted("gear", "/gear/gear", "gear"),)),
    ("/battery_power", "Battery power (kW)", (
        Plotted("battery_power_w", "/battery_power/power", "battery", 1e-3),)),
    # thermal ICE only: the other ICE models send NaN, and the view is left out
    ("/engine_temps", "Engine + gearbox temps (°C)", (
        Plotted("coolant_temp_k", "/engine_temps/coolant", "coolant", 1.0, -ZERO_C_K),
        Plotted("oil_temp_k", "/engine_temps/oil", "oil", 1.0, -ZERO_C_K),
        Plotted("catalyst_temp_k", "/engine_temps/catalyst", "catalyst", 1.0, -ZERO_C_K),
        Plotted("gearbox_oil_temp_k", "/engine_temps/gearbox_oil", "gearbox oil", 1.0,
                -ZERO_C_K))),
)
PLOTTED: tuple[Plotted, ...] = tuple(p for _, _, chans in VIEWS for p in chans)
# Model time per envelope bin: at most 2 points per bin and channel, i.e. <= 100 Hz.
BIN_S = 0.02
# The bridge hands the viewer what it has about this often (wall time).
SEND_PERIOD_S = 0.2
WINDOW_S = 60.0
TERMINAL_STATES = frozenset({"finished", "aborted", "fault"})


def rerun_executable() -> str:
    """The native `rerun` binary shipped in rerun-sdk (package `rerun_cli`), else `rerun` on
    PATH. The binary itself, not the Python wrapper script, so the process we stop is the one
    that listens."""
    import rerun_cli  # type: ignore[import-untyped]

    native = Path(rerun_cli.__file__).with_name("rerun")
    if native.is_file():
        return str(native)
    local = Path(sys.executable).with_name("rerun")
    if local.is_file():
        return str(local)
    found = shutil.which("rerun")
    if found is None:
        raise FileNotFoundError("the `rerun` command from rerun-sdk is not installed")
    return found


ALL_ENTITIES = frozenset(p.entity for p in PLOTTED)


def blueprint(entities: set[str] | frozenset[str] = ALL_ENTITIES) -> rrb.Blueprint:
    """The live / replay layout: the views that have at least one of `entities`."""
    window = rrb.VisibleTimeRanges(timeline=TIMELINE,
                                   start=rr.TimeRangeBoundary.cursor_relative(seconds=-WINDOW_S),
                                   end=rr.TimeRangeBoundary.cursor_relative())
    plots = [rrb.TimeSeriesView(origin=origin, name=name, time_ranges=window)
             for origin, name, chans in VIEWS if any(c.entity in entities for c in chans)]
    half = (len(plots) + 1) // 2
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(*plots[:half]),
            rrb.Vertical(*plots[half:], rrb.TextLogView(origin="/mode", name="HEV mode"),
                         rrb.TextLogView(origin="/alarms", name="Alarms and events")),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=TIMELINE, play_state="following"),
        collapse_panels=True,
    )


def envelope(t_s: np.ndarray, values: np.ndarray, bin_s: float = BIN_S
             ) -> list[np.ndarray]:
    """Rows to keep per channel (index arrays into `t_s`, increasing): in each `bin_s` of
    model time, the row of the channel's minimum and the row of its maximum (one row if they
    coincide); NaN samples are never kept."""
    if len(t_s) == 0:
        return [np.zeros(0, dtype=np.int64) for _ in range(values.shape[1])]
    bins = np.floor(t_s / bin_s + 1e-6).astype(np.int64)
    starts = np.flatnonzero(np.r_[True, bins[1:] != bins[:-1]])
    owner = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(t_s)]))
    lo = np.where(np.isnan(values), np.inf, values)
    hi = np.where(np.isnan(values), -np.inf, values)
    mins = np.minimum.reduceat(lo, starts, axis=0)[owner]  # each row's bin extremes
    maxs = np.maximum.reduceat(hi, starts, axis=0)[owner]

    def first_per_bin(rows: np.ndarray) -> np.ndarray:
        return rows[np.r_[True, owner[rows][1:] != owner[rows][:-1]]] if rows.size else rows

    keep = []
    for j in range(values.shape[1]):
        rows = np.union1d(first_per_bin(np.flatnonzero(lo[:, j] == mins[:, j])),
                          first_per_bin(np.flatnonzero(hi[:, j] == maxs[:, j])))
        keep.append(rows[np.isfinite(values[rows, j])])
    return keep


class RerunServer:
    """`rerun --serve-web` on loopback as a child process, analytics off, memory bounded."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.config_home = settings.data_dir / "rerun-home"
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def env(self) -> dict[str, str]:
        # Rerun keeps analytics.json under $XDG_CONFIG_HOME/rerun; a private folder keeps the
        # user's own choice untouched and ours fixed to "disabled".
        return {**os.environ, "XDG_CONFIG_HOME": str(self.config_home.resolve()),
                "XDG_DATA_HOME": str((self.config_home / "data").resolve())}

    def command(self) -> list[str]:
        s = self.settings
        return [rerun_executable(), "--serve-web", "--bind", s.rerun_bind,
                "--port", str(s.rerun_grpc_port), "--web-viewer-port", str(s.rerun_web_port),
                "--server-memory-limit", s.rerun_server_memory_limit,
                # a late viewer gets the live end of the buffered history first
                "--newest-first"]

    def disable_analytics(self) -> None:
        """rerun 0.41 reads `analytics_enabled` from $XDG_CONFIG_HOME/rerun/analytics.json
        (there is no env var to turn it off, only FORCE_RERUN_ANALYTICS to force it on);
        `rerun analytics disable` writes that file in our private config home."""
        self.config_home.mkdir(parents=True, exist_ok=True)
        subprocess.run([rerun_executable(), "analytics", "disable"], env=self.env, check=True,
                       capture_output=True, timeout=30)
        # The disable command queues a local event about itself before the switch applies;
        # with analytics off it is never sent, and we do not keep it either.
        pending = self.config_home / "data" / "rerun" / "analytics"
        for path in pending.glob("*.json"):
            path.unlink(missing_ok=True)

    def start(self, timeout_s: float = 20.0) -> None:
        self.disable_analytics()
        self._launch(timeout_s)

    def restart(self, timeout_s: float = 20.0) -> None:
        """A new process with an empty buffer (same ports)."""
        self.stop()
        self._launch(timeout_s)

    def _launch(self, timeout_s: float) -> None:
        # Output to a file, not a pipe: an undrained pipe would block rerun once it fills.
        self.log_path = self.config_home / "rerun.log"
        with self.log_path.open("ab") as log_file:
            self.proc = subprocess.Popen(self.command(), env=self.env, stdin=subprocess.DEVNULL,
                                         stdout=log_file, stderr=log_file,
                                         # its own session: a Ctrl-C in the terminal of
                                         # `python -m backend` reaches the backend only,
                                         # which flushes its streams, then stops rerun;
                                         # a killed backend takes it along (parent death)
                                         start_new_session=True,
                                         preexec_fn=die_with_parent())
        deadline = time.monotonic() + timeout_s
        while not (self._port_open(self.settings.rerun_grpc_port)
                   and self._port_open(self.settings.rerun_web_port)):
            if self.proc.poll() is not None:
                err = self.log_path.read_text(errors="replace")
                raise RuntimeError(f"rerun exited with {self.proc.returncode}: {err[-500:]}")
            if time.monotonic() > deadline:
                self.stop()
                raise TimeoutError(f"rerun did not listen on {self.settings.rerun_grpc_port} "
                                   f"within {timeout_s} s")
            time.sleep(0.05)

    def _port_open(self, port: int) -> bool:
        with socket.socket() as sock:
            sock.settimeout(0.2)
            return sock.connect_ex((self.settings.rerun_bind, port)) == 0

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self) -> None:
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self.proc = None


@dataclass(slots=True)
class LiveStream:
    """A bench's live recording: telemetry rows waiting for their envelope bin to close."""

    bench: str
    run_id: str
    rec: rr.RecordingStream
    names: tuple[str, ...] = ()
    t: list[np.ndarray] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)
    breaks: list[float] = field(default_factory=list)  # model times where samples were lost
    last_t: float | None = None
    entities: set[str] = field(default_factory=set)  # plotted entities with a finite point
    layout: frozenset[str] | None = None  # entities of the layout sent
    sent_wall: float = 0.0
    t_sent: float | None = None  # model time of the newest row handed to Rerun


class RerunBridge:
    """Telemetry -> Rerun recordings (one per run) on the server's gRPC proxy.

    `on_sent(bench, run_id, t_s)`, if given, is told (from the bridge thread) the model time
    up to which the viewer has the run's data: the console shows how far the plots are
    behind its tiles."""

    def __init__(self, settings: Settings, *, start_server: bool = True,
                 save_rrd: bool | None = None, queue_size: int = 1024,
                 on_sent: Any = None) -> None:
        self.settings = settings
        self.server = RerunServer(settings) if start_server else None
        self.save_rrd = settings.rerun_save_rrd if save_rrd is None else save_rrd
        self.on_sent = on_sent
        self._queue: queue.Queue[tuple[str, Any]] = queue.Queue(maxsize=queue_size)
        self._thread: threading.Thread | None = None
        self._streams: dict[str, LiveStream] = {}  # by bench
        self._last_mode: dict[str, str] = {}
        self._last_alarms: dict[str, tuple[str, ...]] = {}
        # Runs whose recording was closed at their end; late messages for them are dropped
        # instead of reopening the recording.
        self._closed: set[str] = set()
        self.dropped = 0
        self.batches = 0
        self.restarts = 0

    # lifecycle --------------------------------------------------------------------------
    def start(self) -> None:
        if self.server is not None:
            self.server.start()
        self._thread = threading.Thread(target=self._drain, name="rerun-bridge", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        if self._thread is not None:
            self._queue.put(("stop", None))
            self._thread.join(timeout=10)
            self._thread = None
        server_gone = self.server is not None and not self.server.running
        for live in self._streams.values():
            try:
                if server_gone:
                    # Killed from outside: flushing would wait for a connection that never
                    # comes. The viewer's copy is lost; the recording is the worker's.
                    log.info("rerun process already gone: live view of %s not flushed",
                             live.run_id)
                else:
                    self._send(live, final=True)
                    live.rec.flush()
                live.rec.disconnect()
            except RuntimeError as exc:
                log.info("rerun stream of %s not flushed at shutdown: %s", live.run_id, exc)
        self._streams.clear()
        if self.server is not None:
            self.server.stop()

    def flush(self, timeout_s: float = 10.0) -> None:
        """Wait until queued items are logged and flushed (tests, run end)."""
        done = threading.Event()
        self._put(("flush", done), block=True)
        done.wait(timeout_s)

    # sinks (zenoh threads) --------------------------------------------------------------
    def on_telemetry(self, bench: str, names: tuple[str, ...], batch: Any) -> None:
        self._put(("telemetry", (bench, names, batch)))

    def on_status(self, bench: str, status: dict[str, Any]) -> None:
        self._put(("status", (bench, status)))

    def on_event(self, bench: str, event: dict[str, Any]) -> None:
        self._put(("event", (bench, event)))

    def _put(self, item: tuple[str, Any], block: bool = False) -> None:
        try:
            self._queue.put(item, block=block, timeout=5 if block else None)
        except queue.Full:
            self.dropped += 1

    # the bridge thread ------------------------------------------------------------------
    def _drain(self) -> None:
        while True:
            try:
                kind, item = self._queue.get(timeout=SEND_PERIOD_S)
            except queue.Empty:
                kind, item = "tick", None
            if kind == "stop":
                return
            try:
                if kind == "telemetry":
                    self._log_batch(*item)
                elif kind == "status":
                    self._log_status(*item)
                elif kind == "event":
                    self._log_event(*item)
                elif kind == "flush":
                    for live in self._streams.values():
                        self._send(live, final=True)
                        live.rec.flush()
                    item.set()
                now = time.monotonic()
                for live in self._streams.values():
                    if now - live.sent_wall >= SEND_PERIOD_S:
                        self._send(live)
            except Exception:
                # Rerun is a viewer: a failure here must not stop the bridge, nor the run.
                log.exception("rerun bridge failed on %s", kind)

    def recording(self, bench: str, run_id: str) -> LiveStream | None:
        current = self._streams.get(bench)
        if current is not None and current.run_id == run_id:
            return current
        if run_id in self._closed:
            return None
        if RUN_ID_RE.fullmatch(run_id) is None:  # it names the .rrd file and its folder
            log.warning("live data for the invalid run id %r ignored", run_id[:80])
            self._closed.add(run_id)
            return None
        if current is not None:
            self._send(current, final=True)
            current.rec.flush()
            current.rec.disconnect()
            del self._streams[bench]
        if self.server is not None and not self._streams:
            # A fresh server holds this run only: a viewer that connects (or reloads) gets
            # the current run, not the end of the previous one, and its memory starts empty.
            self.server.restart()
            self.restarts += 1
        live = self._streams[bench] = LiveStream(bench, run_id, self._open(run_id))
        return live

    def _close(self, bench: str, run_id: str) -> None:
        current = self._streams.get(bench)
        if current is not None and current.run_id == run_id:
            self._send(current, final=True)
            current.rec.flush()
            current.rec.disconnect()  # also finalises the .rrd file sink
            del self._streams[bench]
        self._closed.add(run_id)

    def _open(self, recording_id: str) -> rr.RecordingStream:
        """A live run's recording: to the viewer's gRPC proxy (and a .rrd file if saved)."""
        sinks: list[Any] = [rr.GrpcSink(self.settings.rerun_grpc_url)]
        if self.save_rrd:
            folder = self.settings.runs_dir / recording_id
            folder.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(folder / f"{recording_id}.rrd")))
        return _stream(recording_id, sinks)

    def _log_batch(self, bench: str, names: tuple[str, ...], batch: Any) -> None:
        run_id = batch.run_id
        if not run_id:
            return  # between runs there is no recording to log into
        live = self.recording(bench, str(run_id))
        if live is None:
            return
        values = np.asarray(batch.values, dtype=np.float64)
        if values.shape[0] == 0:
            return
        if names != live.names:
            self._send(live, final=True)  # rows of one layout per envelope
            live.names = names
        t_s = batch.t0_s + batch.dt_s * np.arange(values.shape[0])
        if live.last_t is not None and t_s[0] > live.last_t + 1.5 * batch.dt_s:
            live.breaks.append(live.last_t + batch.dt_s)  # telemetry lost: no line across
        elif live.last_t is not None and t_s[0] <= live.last_t:
            return  # a repeated or late batch: the viewer's lines go forward in model time
        live.last_t = float(t_s[-1])
        live.t.append(t_s)
        live.values.append(values)
        self.batches += 1

    def _send(self, live: LiveStream, final: bool = False) -> None:
        """Hand the viewer the envelope of the rows whose bin is complete (all if `final`)."""
        live.sent_wall = time.monotonic()
        if not live.t:
            return
        t_s = np.concatenate(live.t)
        values = np.concatenate(live.values)
        n = len(t_s)
        if not final:
            # the newest bin may still grow: keep it for the next send
            last_bin = np.floor(t_s[-1] / BIN_S + 1e-6)
            n = int(np.searchsorted(np.floor(t_s / BIN_S + 1e-6), last_bin, side="left"))
            if n == 0:
                return
        live.t, live.values = ([t_s[n:]], [values[n:]]) if n < len(t_s) else ([], [])
        cut = t_s[n - 1]
        breaks = np.array([b for b in live.breaks if b <= cut])
        live.breaks = [b for b in live.breaks if b > cut]
        live.entities |= log_envelope(live.rec, live.names, t_s[:n], values[:n], breaks)
        if live.entities and live.layout != frozenset(live.entities):
            # the views the run's data has (a map-ICE run: no engine temperatures)
            live.layout = frozenset(live.entities)
            live.rec.send_blueprint(blueprint(live.layout), make_active=True,
                                    make_default=True)
        live.t_sent = float(cut)
        if self.on_sent is not None:
            self.on_sent(live.bench, live.run_id, float(cut))

    def _log_status(self, bench: str, status: dict[str, Any]) -> None:
        run_id = status.get("run_id")
        if not run_id:
            return
        current = self._streams.get(bench)
        if str(status.get("state")) in TERMINAL_STATES and (
                current is None or current.run_id != run_id):
            return  # the end of a run the viewer did not see (e.g. before a backend restart)
        live = self.recording(bench, str(run_id))
        if live is None:
            return
        rec = live.rec
        rec.set_time(TIMELINE, duration=float(status.get("t_s") or 0.0))
        mode = str(status.get("hev_mode") or "")
        if mode and self._last_mode.get(bench) != mode:
            self._last_mode[bench] = mode
            rec.log("/mode", rr.TextLog(mode, level="INFO"))
        alarms = tuple(map(str, status.get("alarms") or ()))
        if alarms != self._last_alarms.get(bench, ()):
            self._last_alarms[bench] = alarms
            rec.log("/alarms", rr.TextLog("active alarms: " + (", ".join(alarms) or "none"),
                                          level="WARN" if alarms else "INFO"))
        if str(status.get("state")) in TERMINAL_STATES:
            rec.log("/alarms", rr.TextLog(f"run {status.get('state')}", level="INFO"))
            self._close(bench, str(run_id))

    def _log_event(self, bench: str, event: dict[str, Any]) -> None:
        run_id = event.get("run_id")
        if not run_id:
            return
        live = self.recording(bench, str(run_id))
        if live is None:
            return
        live.rec.set_time(TIMELINE, duration=float(event.get("t_s") or 0.0))
        level = {"warning": "WARN", "error": "ERROR", "critical": "CRITICAL"}.get(
            str(event.get("severity")), "INFO")
        live.rec.log("/alarms", rr.TextLog(f"[{event.get('kind')}] {event.get('message')}",
                                           level=level))

    # replay -----------------------------------------------------------------------------
    def replay_mdf(self, run_id: str, path: Path, out: Path) -> int:
        """Write a recorded run (MDF4) as recording `<run_id>-replay` to the .rrd file ``out``
        (opened by a web viewer of its own, by URL), as the live view shows it (envelope,
        operator units). Never into the live gRPC proxy: the viewer shows the newest
        recording it receives, so a replay sent there would take the console's live view
        away from the running run.

        Returns the number of samples read (0: no plotted channel in the file)."""
        from asammdf import MDF

        tmp = out.with_suffix(".rrd.part")
        with MDF(path) as mdf:
            present = tuple(p.channel for p in PLOTTED if p.channel in mdf.channels_db)
            if not present:
                return 0
            signals = mdf.select(list(present))
            t_s = np.asarray(signals[0].timestamps, dtype=np.float64)
            values = np.column_stack([
                np.interp(t_s, s.timestamps, np.asarray(s.samples, dtype=np.float64))
                for s in signals])
        finite = {p.entity for p in PLOTTED if p.channel in present
                  and np.isfinite(values[:, present.index(p.channel)]).any()}
        rec = _stream(f"{run_id}-replay", [rr.FileSink(str(tmp))], finite)
        try:
            log_envelope(rec, present, t_s, values)
            rec.flush()
        finally:
            rec.disconnect()  # finalises the file
        tmp.replace(out)  # readers never see a half-written file
        return len(t_s)


def _stream(recording_id: str, sinks: list[Any],
            entities: set[str] | frozenset[str] | None = None) -> rr.RecordingStream:
    """One recording with its name and the series styles; with the layout if `entities` (the
    plotted ones) is known, else `send_layout` sends it once they are."""
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
    if entities is None:
        rec.set_sinks(*sinks)
    else:
        rec.set_sinks(*sinks, default_blueprint=blueprint(entities))
    rec.send_recording_name(recording_id)
    for p in PLOTTED:
        # min/max when zoomed out too: an average would draw values never recorded
        rec.log(p.entity, rr.SeriesLines(names=[p.label], aggregation_policy="minmax"),
                static=True)
    return rec


def log_envelope(rec: rr.RecordingStream, names: tuple[str, ...], t_s: np.ndarray,
                 values: np.ndarray, breaks: np.ndarray | None = None) -> set[str]:
    """Each plotted channel in `names` (rows x channels) as its `envelope`, in operator
    units; at each model time in `breaks` (samples lost before it) a NaN ends the line.
    Returns the entities that got a finite point."""
    index = {name: i for i, name in enumerate(names)}
    present = [p for p in PLOTTED if p.channel in index]
    if not present:
        return set()
    cols = values[:, [index[p.channel] for p in present]]
    got = set()
    for p, rows in zip(present, envelope(t_s, cols), strict=True):
        t = t_s[rows]
        v = cols[rows, present.index(p)] * p.scale + p.offset
        if rows.size:
            got.add(p.entity)
        if rows.size and breaks is not None and breaks.size:
            t = np.r_[t, breaks]
            v = np.r_[v, np.full(breaks.size, np.nan)]
            order = np.argsort(t, kind="stable")
            t, v = t[order], v[order]
        if t.size:
            rec.send_columns(p.entity, indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                             columns=rr.Scalars.columns(scalars=v))
    return got
