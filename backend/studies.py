"""Design studies launched from the console: the study files offered and the runner.

Boundary: files under ``<data_dir>/studies/<id>/`` and the study child processes. A study
runs as ``python -m realtime_worker study <out>/study.yaml --out <out>`` (the study file as
it was at launch, copied into its folder) on the configured scheduler (backend settings
``study_*``: a TLS LocalCluster by default); ``realtime_worker/offline/study.py`` writes
``progress.json`` after every point, the results table and the plots into that folder, and
the child's output goes to ``study.log``. The runner's own thread starts queued studies (at
most ``study_max_running`` at once), watches them end and ends those cancelled (SIGTERM to
the child's process group, SIGKILL after a grace period). Children get a parent-death signal
bound to that thread, so none outlives the backend; a study the backend was running when it
stopped is ``interrupted`` at the next start and can be resumed (a study run again runs
only the points it lacks).

States: queued -> running -> done | failed; cancelling -> cancelled; interrupted (the backend
stopped while it ran); a cancelled, failed or interrupted study can be resumed (queued
again).
"""

from __future__ import annotations

import json
import logging
import os
import secrets
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from backend.procs import die_with_parent
from backend.repos import Repo
from backend.settings import Settings
from realtime_worker.io.study_files import (
    PROGRESS_FILE,
    Study,
    StudyError,
    parse_study,
    planned_points,
)

log = logging.getLogger("hevbench.backend.studies")
REPO_ROOT = Path(__file__).resolve().parents[1]
ACTIVE = ("queued", "running", "cancelling")
RESUMABLE = ("cancelled", "failed", "interrupted")
MAX_STUDY_YAML_BYTES = 64 * 1024
# the files of a study's folder the API serves (offline/study_plots.py, offline/study.py)
SERVED_FILES = {"study.png": "image/png", "pareto.png": "image/png",
                "fig5_points.png": "image/png",
                "index.html": "text/html; charset=utf-8", "results.csv": "text/csv",
                "results.parquet": "application/vnd.apache.parquet",
                "study.log": "text/plain; charset=utf-8"}
INTERRUPTED = ("the backend stopped while the study ran; resume it to run the points it "
               "lacks (the finished ones are kept)")
CANCEL_GRACE_S = 5.0


class StudyConflict(ValueError):
    """An upload whose study name is taken, or a state change the study's state forbids."""


@dataclass(frozen=True, slots=True)
class StudyFile:
    """A study file offered: ``builtin`` (the studies folder, by file name) or ``uploaded``."""

    name: str
    source: str
    owner: str | None
    text: str


class StudyFiles:
    """The study files offered: ``<studies_dir>/*.yaml`` and those uploaded (the
    ``study_files`` table, by the study's ``name``)."""

    def __init__(self, folder: Path, repo: Repo) -> None:
        self.folder = folder
        self.repo = repo

    def all(self) -> list[StudyFile]:
        out = [StudyFile(p.stem, "builtin", None, p.read_text(encoding="utf-8"))
               for p in sorted(self.folder.glob("*.yaml")) if p.is_file()]
        out += [StudyFile(r["name"], "uploaded", r["owner"], r["yaml"])
                for r in self.repo.study_files()]
        return out

    def get(self, name: str) -> StudyFile | None:
        return next((f for f in self.all() if f.name == name), None)

    def add(self, text: str, owner: str, filename: str) -> StudyFile:
        """Check an uploaded study file and keep it under its study's name; raises StudyError
        (naming the problem) or StudyConflict (the name is taken)."""
        study = parse_study(text, f"study file {filename}")
        if self.get(study.name) is not None:
            raise StudyConflict(f"a study file {study.name!r} exists already: rename the study "
                                "(its name:) or delete the uploaded one first")
        self.repo.add_study_file(study.name, owner, text)
        return StudyFile(study.name, "uploaded", owner, text)

    @staticmethod
    def describe(f: StudyFile) -> dict[str, Any]:
        """What the Studies page shows of a file; ``error`` when it does not validate."""
        base: dict[str, Any] = {"name": f.name, "source": f.source, "owner": f.owner}
        try:
            st = parse_study(f.text, f"study file {f.name}")
        except StudyError as exc:
            return {**base, "error": str(exc)}
        return {**base, "error": None, "study_name": st.name, "description": st.description,
                "vehicle": st.vehicle, "cycles": st.cycles, "dt_s": st.dt_s,
                "design": st.design.kind, "points": planned_points(st),
                "factors": [fa.path for fa in st.factors], "objectives": st.objectives}


def study_command(settings: Settings, out: Path) -> list[str]:
    """The child's command line: the study in its folder on the configured scheduler."""
    cmd = [sys.executable, "-m", "realtime_worker", "study", str(out / "study.yaml"),
           "--out", str(out), "--quiet", "--workers", str(settings.study_workers)]
    if settings.study_scheduler is not None:
        cmd += ["--scheduler", settings.study_scheduler]
        if settings.study_tls_ca_file is not None:
            cmd += ["--tls-ca-file", str(Path(settings.study_tls_ca_file).resolve()),
                    "--tls-cert", str(Path(str(settings.study_tls_cert)).resolve()),
                    "--tls-key", str(Path(str(settings.study_tls_key)).resolve())]
    return cmd


def _log_tail(path: Path, lines: int = 8, chars: int = 2000) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""
    kept = [ln for ln in text.splitlines() if ln.strip()][-lines:]
    return "\n".join(kept)[-chars:]


def _ours(pid: int, out: Path) -> bool:
    """Whether process ``pid`` is still the study child of folder ``out`` (its command line
    names the folder: a pid reused by another process is not)."""
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return False
    return str(out).encode() in cmd


class StudyRunner:
    """Starts queued studies, watches them, cancels them; state in the ``studies`` table."""

    def __init__(self, repo: Repo, settings: Settings, poll_s: float = 0.25) -> None:
        self.repo = repo
        self.settings = settings
        self.poll_s = poll_s
        self.root = settings.studies_out_dir.resolve()
        self._procs: dict[str, subprocess.Popen[bytes]] = {}
        self._cancel_at: dict[str, float] = {}
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def out_dir(self, study_id: str) -> Path:
        return self.root / study_id

    # called by the routes --------------------------------------------------------------------
    def launch(self, f: StudyFile, study: Study, user: str) -> str:
        """Queue study file ``f`` (already checked: ``study``); returns the new study's id."""
        study_id = f"{study.name}-{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(3)}"
        out = self.out_dir(study_id)
        out.mkdir(parents=True)
        (out / "study.yaml").write_text(f.text, encoding="utf-8")
        self.repo.add_study(study_id, study.name, f.name, f.source, user)
        self.repo.update_study(study_id, progress=self._queued_progress(study))
        self._wake.set()
        return study_id

    def resume(self, study_id: str) -> None:
        with self._lock:
            row = self.repo.study(study_id)
            if row is None or row["state"] not in RESUMABLE:
                state = row["state"] if row else "gone"
                raise StudyConflict(f"study {study_id} is {state}: only a cancelled, failed or "
                                    "interrupted study can be resumed")
            (self.out_dir(study_id) / PROGRESS_FILE).unlink(missing_ok=True)
            self.repo.update_study(study_id, state="queued", reason=None, ended_at=None,
                                   pid=None)
        self._wake.set()

    def cancel(self, study_id: str, user: str) -> str:
        """Cancel a queued or running study; returns its state after (cancelled or
        cancelling: its process ends within the grace period)."""
        with self._lock:
            row = self.repo.study(study_id)
            if row is None or row["state"] not in ("queued", "running"):
                state = row["state"] if row else "gone"
                raise StudyConflict(f"study {study_id} is {state}: only a queued or running "
                                    "study can be cancelled")
            reason = f"cancelled by {user}"
            proc = self._procs.get(study_id)
            if proc is None:
                self.repo.update_study(study_id, state="cancelled", reason=reason,
                                       ended_at=time.time())
                return "cancelled"
            self.repo.update_study(study_id, state="cancelling", reason=reason)
            self._cancel_at[study_id] = time.monotonic()
            self._signal(proc, signal.SIGTERM)
        self._wake.set()
        return "cancelling"

    def progress(self, row: dict[str, Any]) -> dict[str, Any] | None:
        """The study's progress: its progress.json (written by the study after each point)
        while there is one, else the last one stored."""
        try:
            got = json.loads((self.out_dir(row["id"]) / PROGRESS_FILE).read_text())
        except (OSError, ValueError):
            stored: dict[str, Any] | None = row["progress"]
            return stored
        return {k: got.get(k) for k in ("total", "done", "failed", "cached", "updated_at")}

    # the runner's thread -------------------------------------------------------------------------
    def start(self) -> None:
        self._recover()
        self._thread = threading.Thread(target=self._run, name="studies", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=30)

    def _recover(self) -> None:
        """At start: a study recorded as running belonged to a backend that stopped (its child
        died with it; one that did not is ended now): interrupted."""
        for row in self.repo.studies(("running", "cancelling")):
            pid = row["pid"]
            if pid and _ours(int(pid), self.out_dir(row["id"])):
                try:
                    os.killpg(int(pid), signal.SIGKILL)
                except OSError:
                    pass
            state = "cancelled" if row["state"] == "cancelling" else "interrupted"
            self.repo.update_study(row["id"], state=state, ended_at=time.time(), pid=None,
                                   reason=row["reason"] if state == "cancelled" else INTERRUPTED,
                                   progress=self.progress(row))

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                try:
                    self._tick()
                except Exception:  # a study's trouble must not end the runner
                    log.exception("study runner")
                self._wake.wait(self.poll_s)
                self._wake.clear()
        finally:
            self._shutdown()

    def _tick(self) -> None:
        with self._lock:
            for study_id, proc in list(self._procs.items()):
                rc = proc.poll()
                if rc is not None:
                    self._finished(study_id, rc)
                elif (study_id in self._cancel_at
                      and time.monotonic() - self._cancel_at[study_id] > CANCEL_GRACE_S):
                    self._signal(proc, signal.SIGKILL)
            queued = sorted(self.repo.studies(("queued",)), key=lambda r: r["created_at"])
            for row in queued[:max(0, self.settings.study_max_running - len(self._procs))]:
                self._spawn(row)

    def _spawn(self, row: dict[str, Any]) -> None:
        out = self.out_dir(row["id"])
        env = {**os.environ,
               "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO_ROOT),
                                                           os.environ.get("PYTHONPATH")]))}
        try:
            with (out / "study.log").open("ab") as logf:
                proc = subprocess.Popen(study_command(self.settings, out), cwd=REPO_ROOT,
                                        env=env, stdin=subprocess.DEVNULL, stdout=logf,
                                        stderr=subprocess.STDOUT, start_new_session=True,
                                        preexec_fn=die_with_parent())
        except OSError as exc:
            self.repo.update_study(row["id"], state="failed", ended_at=time.time(),
                                   reason=f"could not start the study process: {exc}")
            return
        self._procs[row["id"]] = proc
        self.repo.update_study(row["id"], state="running", pid=proc.pid,
                               started_at=row["started_at"] or time.time())
        log.info("study %s started (pid %d)", row["id"], proc.pid)

    def _finished(self, study_id: str, rc: int) -> None:
        self._procs.pop(study_id)
        row = self.repo.study(study_id)
        if row is None:
            return
        if self._cancel_at.pop(study_id, None) is not None:
            state, reason = "cancelled", row["reason"]
        elif rc == 0:
            state, reason = "done", None
        else:
            tail = _log_tail(self.out_dir(study_id) / "study.log")
            state, reason = "failed", f"the study process exited with {rc}" + (
                f":\n{tail}" if tail else "")
        self.repo.update_study(study_id, state=state, reason=reason, ended_at=time.time(),
                               pid=None, progress=self.progress(row))
        log.info("study %s %s", study_id, state)

    def _shutdown(self) -> None:
        with self._lock:
            for proc in self._procs.values():
                self._signal(proc, signal.SIGTERM)
            for study_id, proc in list(self._procs.items()):
                try:
                    proc.wait(timeout=CANCEL_GRACE_S)
                except subprocess.TimeoutExpired:
                    self._signal(proc, signal.SIGKILL)
                    proc.wait(timeout=CANCEL_GRACE_S)
                row = self.repo.study(study_id)
                cancelled = self._cancel_at.pop(study_id, None) is not None
                if row is not None:
                    self.repo.update_study(
                        study_id, state="cancelled" if cancelled else "interrupted",
                        reason=row["reason"] if cancelled else INTERRUPTED,
                        ended_at=time.time(), pid=None, progress=self.progress(row))
            self._procs.clear()

    @staticmethod
    def _signal(proc: subprocess.Popen[bytes], sig: signal.Signals) -> None:
        """``sig`` to the child's process group (it and its Dask worker processes)."""
        try:
            os.killpg(proc.pid, sig)
        except OSError:
            pass

    @staticmethod
    def _queued_progress(study: Study) -> dict[str, Any]:
        return {"total": planned_points(study), "done": 0, "failed": 0, "cached": 0,
                "updated_at": time.time()}
