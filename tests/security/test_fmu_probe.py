"""An FMU whose native code crashes or hangs takes down no process of ours.

Before the worker loads an FMU's library, and when the backend checks an upload, the FMU is
tried in a probe process (``realtime_worker/io/fmu_probe.py``): load, instantiate,
initialise, a few doSteps, terminate. The misbehaving FMUs are native FMI 2.0 co-simulation
FMUs compiled with gcc in the test (``tests/native_fmu.py``): a null-pointer write in
fmi2Instantiate (SIGSEGV), abort() when the library is loaded, _exit(3) in fmi2DoStep, a
sleep forever in fmi2Instantiate. Real child processes, a real backend (SQLite, zenoh on
loopback) and a real worker process.
"""

from __future__ import annotations

import hashlib
import sys
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import psutil
import pytest
import yaml  # type: ignore[import-untyped]
from fastapi.testclient import TestClient

from backend.app import create_app
from realtime_worker import contract as c
from tests.backend.conftest import Backend, make_settings
from tests.helpers import free_port, start_args
from tests.native_fmu import build_native_fmu

pytest.importorskip("fmpy")
pythonfmu_builder = pytest.importorskip("pythonfmu.builder")

from realtime_worker.io.fmu_ice import FmuMapping  # noqa: E402
from realtime_worker.io.fmu_probe import FmuProbeFailed, probe_fmu  # noqa: E402
from tests.security.worker_rig import running_rig  # noqa: E402
from tests.thermal.test_fmu_ice import ETA, GOOD, LHV_J_KG, build_toy_fmu  # noqa: E402
from tests.worker.conftest import VEHICLE, write_cycle  # noqa: E402
from tests.worker.test_run import DONE, run_json  # noqa: E402

pytestmark = pytest.mark.timeout(420)
MAPPING = FmuMapping.model_validate(GOOD)
PROBE_TIMEOUT_S = 3.0  # the hanging FMU: a short limit for the test


@pytest.fixture(scope="module")
def native(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The native engine FMUs by ``<fault>-<where>``, as files."""
    d = tmp_path_factory.mktemp("native_fmu")
    built = {}
    for fault, where in [("", "instantiate"), ("segv", "instantiate"), ("hang", "instantiate"),
                         ("abort", "load"), ("exit", "dostep"), ("segv", "dostep")]:
        tag = f"{fault or 'good'}-{where}"
        build_native_fmu(d, fault, where)
        built[tag] = d / f"NativeEngine-{tag}.fmu"
    return built


@pytest.fixture(scope="module")
def toy_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_toy_fmu(tmp_path_factory.mktemp("toy_fmu_probe"))


# this process's children before a test (e.g. the resource tracker that multiprocessing
# starts once, at the suite's first Dask LocalCluster, and keeps to the end)
_BEFORE: set[int] = set()


@pytest.fixture
def own_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The probe's temporary folders go here, to be counted; the child processes there are
    before the test are noted."""
    d = tmp_path / "tmp"
    d.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(d))
    _BEFORE.clear()
    _BEFORE.update(p.pid for p in psutil.Process().children(recursive=True))
    return d


def _no_probe_left(tmp: Path) -> None:
    assert list(tmp.iterdir()) == []  # its folder (extracted FMU, stderr) removed
    new = [p for p in psutil.Process().children(recursive=True) if p.pid not in _BEFORE]
    assert new == []  # no probe process (nor one it started) left


def test_a_good_fmu_passes_with_its_outputs(native: dict[str, Path], own_tmp: Path) -> None:
    """The last probe step: 200 rad/s, 80 N m demanded (below the 250 N m full load): torque
    80 N m, fuel 80 * 200 / (0.30 * 43e6) = 1.2403e-3 kg/s, exhaust 600 + 2 * 80 = 760 K."""
    out = probe_fmu(native["good-instantiate"], MAPPING, PROBE_TIMEOUT_S * 10)
    assert out["torque_nm"] == pytest.approx(80.0)
    assert out["fuel_rate_kg_s"] == pytest.approx(1.2403e-3, rel=1e-4)
    assert out["fuel_rate_kg_s"] == pytest.approx(80.0 * 200.0 / (ETA * LHV_J_KG))
    assert out["exhaust_temp_k"] == pytest.approx(760.0)
    _no_probe_left(own_tmp)


@pytest.mark.parametrize(("tag", "reason"), [
    ("segv-instantiate", "its code crashed the probe process with SIGSEGV (Segmentation "
                         "fault) during fmi2Instantiate"),
    ("abort-load", "crashed the probe process with SIGABRT (Aborted) during the loading of "
                   "its shared library"),
    ("segv-dostep", "with SIGSEGV (Segmentation fault) during fmi2DoStep 1 of 3"),
    ("exit-dostep", "the probe process exited with status 3 during fmi2DoStep 1 of 3"),
    ("hang-instantiate", f"the probe did not finish within {PROBE_TIMEOUT_S:g} s (stuck "
                         "during fmi2Instantiate; killed)"),
])
def test_a_misbehaving_fmu_is_refused_naming_what_and_where(
        native: dict[str, Path], own_tmp: Path, tag: str, reason: str) -> None:
    with pytest.raises(FmuProbeFailed) as got:
        probe_fmu(native[tag], MAPPING, PROBE_TIMEOUT_S, label="under test")
    assert reason in got.value.reason, got.value.reason
    assert str(got.value).startswith(f"FMU under test refused: {got.value.reason}")
    assert got.value.timed_out is tag.startswith("hang")
    _no_probe_left(own_tmp)  # the hanging one with it: its process group was killed


def test_an_error_in_the_probe_is_reported_with_its_stage(native: dict[str, Path],
                                                         own_tmp: Path) -> None:
    """An FMU without its binary: fmpy's error when it loads the library, with the stage."""
    broken = own_tmp.parent / "no_binary.fmu"
    with zipfile.ZipFile(native["good-instantiate"]) as src, \
            zipfile.ZipFile(broken, "w") as dst:
        dst.writestr("modelDescription.xml", src.read("modelDescription.xml"))
    with pytest.raises(FmuProbeFailed) as got:
        probe_fmu(broken, MAPPING, PROBE_TIMEOUT_S * 10)
    assert got.value.reason.startswith("the loading of its shared library failed: Exception: "
                                       "Cannot find shared library"), got.value.reason
    assert not got.value.timed_out
    _no_probe_left(own_tmp)


_COUNTING: list[list[str]] = []  # while a test counts: the probe processes started


def _count_probes(event: str, args: tuple[Any, ...]) -> None:
    if event == "subprocess.Popen" and _COUNTING and "realtime_worker.io.fmu_probe" in args[1]:
        _COUNTING[-1].append(str(args[1]))


def test_the_worker_keeps_verdicts_by_sha256(native: dict[str, Path], tmp_path: Path) -> None:
    """A good FMU is probed once per process (another file of the same bytes too), a crashing
    one refused again without a probe; a timeout is not kept. The probe processes are
    counted by Python's audit event for each process started."""
    from realtime_worker.contract.runspec import IceModel
    from realtime_worker.runtime.fmu_cache import probe_once
    from realtime_worker.setup.build import IceChoice

    def choice(path: Path) -> IceChoice:
        return IceChoice(model=IceModel.FMU, fmu_path=path, fmu_mapping_yaml=yaml.safe_dump(GOOD))

    started: list[str] = []
    sys.addaudithook(_count_probes)
    _COUNTING.append(started)
    try:
        probe_once(choice(native["good-instantiate"]), PROBE_TIMEOUT_S * 10, 0.001)
        probe_once(choice(native["good-instantiate"]), PROBE_TIMEOUT_S * 10, 0.001)
        twin = tmp_path / "same_bytes.fmu"
        twin.write_bytes(native["good-instantiate"].read_bytes())
        probe_once(choice(twin), PROBE_TIMEOUT_S * 10, 0.001)
        assert len(started) == 1
        for _ in range(2):
            with pytest.raises(ValueError, match="crashed the probe process with SIGSEGV"):
                probe_once(choice(native["segv-instantiate"]), PROBE_TIMEOUT_S * 10, 0.001)
        assert len(started) == 2
        for _ in range(2):
            with pytest.raises(ValueError, match="did not finish within"):
                probe_once(choice(native["hang-instantiate"]), PROBE_TIMEOUT_S, 0.001)
        assert len(started) == 4
    finally:
        _COUNTING.remove(started)


# ------------------------------------------------------------------ the backend's upload check
@pytest.fixture
def backend(tmp_path: Path) -> Iterator[Backend]:
    port = free_port()
    settings = make_settings(tmp_path, port, fmu_probe_timeout_s=PROBE_TIMEOUT_S)
    with TestClient(create_app(settings)) as client:
        yield Backend(client, client.app.state.services.settings, port)


def _upload(b: Backend, path: Path) -> Any:
    return b.client.post("/api/fmus", headers=b.admin, files={
        "file": ("engine.fmu", path.read_bytes(), "application/octet-stream"),
        "mapping": ("m.yaml", yaml.safe_dump(GOOD).encode(), "text/yaml")})


def test_upload_of_a_crashing_or_hanging_fmu_is_refused(backend: Backend,
                                                        native: dict[str, Path]) -> None:
    b = backend
    r = _upload(b, native["segv-instantiate"])
    assert r.status_code == 422, r.text
    assert r.json()["detail"]["problems"] == [
        "tried in a probe process: its code crashed the probe process with SIGSEGV "
        "(Segmentation fault) during fmi2Instantiate"]
    r = _upload(b, native["hang-instantiate"])
    assert r.status_code == 422, r.text
    assert r.json()["detail"]["problems"] == [
        f"tried in a probe process: the probe did not finish within {PROBE_TIMEOUT_S:g} s "
        "(stuck during fmi2Instantiate; killed)"]
    assert b.client.get("/api/fmus", headers=b.operator).json() == []
    assert list(b.settings.fmus_dir.glob("*")) == []
    # the backend is up and takes a good native FMU
    r = _upload(b, native["good-instantiate"])
    assert r.status_code == 201, r.text
    assert r.json()["sha256"] == hashlib.sha256(
        native["good-instantiate"].read_bytes()).hexdigest()


# ------------------------------------------------------------------ the worker's start
def _start(rig: Any, cycle: Path, fmu: Path, mapping: Path) -> c.RpcReply:
    """A start request as the backend sends one: the FMU's bytes, its sha256, the mapping."""
    reply: c.RpcReply = rig.call("start", start_args(
        cycle, vehicle=VEHICLE, pace="accelerated", speed_factor=4.0, ice_model="fmu",
        fmu_file=fmu, fmu_mapping_file=mapping), timeout_s=60.0)
    return reply


def test_worker_refuses_a_crashing_and_a_hanging_fmu_and_runs_the_next(
        tmp_path: Path, native: dict[str, Path], toy_fmu: Path) -> None:
    """A real worker gets start requests carrying the crashing and the hanging FMU: each is
    refused with what happened; the same worker process (same boot) then runs the toy FMU."""
    cycle = write_cycle(tmp_path / "urban24.csv").resolve()
    mapping = tmp_path / "mapping.yaml"
    mapping.write_text(yaml.safe_dump(GOOD))
    with running_rig(tmp_path / "rig", fmu_probe_timeout_s=PROBE_TIMEOUT_S) as rig:
        assert rig.worker.proc is not None
        first = rig.col.last_status()
        assert first is not None
        for tag, reason in [
                ("segv-instantiate", "its code crashed the probe process with SIGSEGV "
                                     "(Segmentation fault) during fmi2Instantiate"),
                ("hang-instantiate", f"the probe did not finish within {PROBE_TIMEOUT_S:g} s "
                                     "(stuck during fmi2Instantiate; killed)"),
                ("segv-instantiate", "SIGSEGV")]:  # again: the verdict kept, refused again
            rep = _start(rig, cycle, native[tag], mapping)
            assert not rep.ok and rep.error is not None, rep
            assert rep.error.code is c.ErrorCode.REFUSED, rep.error
            assert rep.error.message.startswith("cannot start: FMU "), rep.error.message
            assert reason in rep.error.message, rep.error.message
            assert rig.worker.proc.poll() is None, rig.worker.log_text()
        assert not list((rig.data_dir / "runs").glob("*"))  # refused before anything written
        rep = _start(rig, cycle, toy_fmu, mapping)
        assert rep.ok, (rep.error, rig.worker.log_text()[-3000:])
        run_id = str(rep.result["run_id"])
        st = rig.wait_state(run_id, *DONE, timeout_s=150)
        assert st.state is c.RunState.FINISHED, st
        assert st.boot == first.boot  # the same worker boot ran it
        assert run_json(rig, run_id)["results"]["fmu_step"]["steps"] > 1000
