"""FMUs come only from the backend's store: no start request names a file on the worker.

An admin uploads an FMU with its mapping YAML; the backend checks it (zip, modelDescription
read by fmpy, co-simulation, a binary for the workers' platform, the mapping's variables) and
keeps it by its sha256. A run names it by that hash; the start request carries its bytes,
which the worker checks against the hash before it writes, unzips or loads anything. The toy
engine FMU is built in the test (pythonfmu); real zenoh, real worker processes, SQLite.
"""

from __future__ import annotations

import hashlib
import io
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import msgpack
import pytest
import yaml  # type: ignore[import-untyped]
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.zenoh_identity import credentials_dir
from realtime_worker import contract as c
from realtime_worker.io import zenoh_auth
from tests.backend.conftest import REAL_BENCH, Backend, make_settings, short_cycle_csv
from tests.helpers import free_port, wait_for

pytest.importorskip("fmpy")
pythonfmu_builder = pytest.importorskip("pythonfmu.builder")

from tests.thermal.test_fmu_ice import GOOD, build_toy_fmu  # noqa: E402

pytestmark = pytest.mark.timeout(420)
B = REAL_BENCH
MAPPING = yaml.safe_dump(GOOD)
# An FMI 3.0 co-simulation toy engine (pythonfmu3): torque = min(demand, full load)
FMU3_SOURCE = """
from pythonfmu3 import Fmi3Causality, Fmi3Slave, Fmi3Variability, Float64


class ToyEngine3(Fmi3Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time = 0.0
        self.speed = 0.0
        self.trq_req = 0.0
        self.trq = 0.0
        self.mf_fuel = 0.0
        self.full_load = 250.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        self.register_variable(Float64("speed", causality=Fmi3Causality.input))
        self.register_variable(Float64("trq_req", causality=Fmi3Causality.input))
        self.register_variable(Float64("trq", causality=Fmi3Causality.output))
        self.register_variable(Float64("mf_fuel", causality=Fmi3Causality.output))
        self.register_variable(Float64("full_load", causality=Fmi3Causality.parameter,
                                       variability=Fmi3Variability.tunable))

    def do_step(self, current_time, step_size):
        self.trq = min(self.trq_req, self.full_load)
        self.mf_fuel = max(self.trq * self.speed, 0.0) / (0.3 * 43.0e6)
        return True
"""
MAPPING3 = yaml.safe_dump({"inputs": {"speed_rad_s": "speed", "torque_demand_nm": "trq_req"},
                           "outputs": {"torque_nm": "trq", "fuel_rate_kg_s": "mf_fuel"},
                           "parameters": {"full_load": 200.0}})


@pytest.fixture(scope="module")
def toy_fmu(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    return build_toy_fmu(tmp_path_factory.mktemp("fmu_store")).read_bytes()


@pytest.fixture(scope="module")
def toy_fmu3(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    builder = pytest.importorskip("pythonfmu3.builder")
    d = tmp_path_factory.mktemp("fmu3_store")
    src = d / "toy_engine3.py"
    src.write_text(FMU3_SOURCE)
    return Path(builder.FmuBuilder.build_FMU(src, dest=d)).read_bytes()


@pytest.fixture
def backend(tmp_path: Path) -> Iterator[Backend]:
    port = free_port()
    # rpc timeout: a start builds the FMU ICE while the other suites load the machine
    settings = make_settings(tmp_path, port, fmu_max_bytes=2 << 20, rpc_timeout_s=10.0)
    with TestClient(create_app(settings)) as client:
        b = Backend(client, client.app.state.services.settings, port)
        try:
            yield b
        finally:
            b.stop_workers()


def real_worker(b: Backend) -> None:
    """The real worker (data dir of its own); on a loaded machine its start can take longer
    than start_real_worker's 30 s (50 s measured with the other suites running)."""
    try:
        b.start_real_worker(max_s=200.0)
    except AssertionError:
        wait_for(lambda: b.bench(B).get("alive"), 150.0, "real worker alive (slow start)", 0.2)


def upload(b: Backend, data: bytes, mapping: str = MAPPING, who: str = "admin",
           name: str | None = "toy engine") -> Any:
    return b.client.post("/api/fmus", headers=getattr(b, who),
                         data={"name": name} if name else {},
                         files={"file": ("engine.fmu", data, "application/octet-stream"),
                                "mapping": ("mapping.yaml", mapping.encode(), "text/yaml")})


def rezip(data: bytes, change: Callable[[str, bytes], tuple[str, bytes] | None]) -> bytes:
    """The FMU with each member passed through ``change`` (None: left out)."""
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(data)) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            got = change(info.filename, src.read(info))
            if got is not None:
                dst.writestr(got[0], got[1])
    return out.getvalue()


def _model_exchange_only(name: str, body: bytes) -> tuple[str, bytes]:
    if name != "modelDescription.xml":
        return name, body
    text = body.decode()
    start = text.index("<CoSimulation")
    end = text.index("/>", start) + 2
    return name, (text[:start] + '<ModelExchange modelIdentifier="ToyEngine"/>'
                  + text[end:]).encode()


def _corrupt(data: bytes) -> bytes:
    """One byte of the shared library flipped: the zip's CRC no longer matches."""
    at = data.index(b"\x7fELF") + 4096
    return data[:at] + bytes([data[at] ^ 0xFF]) + data[at + 1:]


def test_only_an_admin_uploads_and_deletes_operators_list(backend: Backend,
                                                           toy_fmu: bytes) -> None:
    b = backend
    assert upload(b, toy_fmu, who="operator").status_code == 403
    r = upload(b, toy_fmu)
    assert r.status_code == 201, r.text
    item = r.json()
    sha = hashlib.sha256(toy_fmu).hexdigest()
    assert (item["sha256"], item["name"], item["fmi_version"], item["size"]) == \
        (sha, "toy engine", "2.0", len(toy_fmu))
    assert "linux64" in item["platforms"] and item["uploaded_by"] == "admin"
    assert (b.settings.fmus_dir / f"{sha}.fmu").read_bytes() == toy_fmu
    assert upload(b, toy_fmu).status_code == 409  # stored already
    assert b.client.get("/api/fmus", headers=b.viewer).status_code == 403
    listed = b.client.get("/api/fmus", headers=b.operator).json()
    assert [x["sha256"] for x in listed] == [sha] and listed[0]["mapping_yaml"] == MAPPING
    # the start form offers them: RunSpec.fmu is a select of the stored FMUs
    prop = b.client.get("/api/runspec/schema", headers=b.viewer).json()["properties"]["fmu"]
    assert prop["x-options"] == "fmus" and "fmu_path" not in str(prop)
    assert b.client.delete(f"/api/fmus/{sha}", headers=b.operator).status_code == 403
    assert b.client.delete(f"/api/fmus/{sha}", headers=b.admin).status_code == 200
    assert b.client.get("/api/fmus", headers=b.operator).json() == []
    assert not (b.settings.fmus_dir / f"{sha}.fmu").exists()
    assert b.client.delete(f"/api/fmus/{sha}", headers=b.admin).status_code == 404
    assert b.client.delete("/api/fmus/..%2Fx", headers=b.admin).status_code in (404, 422)


@pytest.mark.parametrize(("make", "mapping", "reason"), [
    (lambda fmu: b"time_s,speed_kmh\n0,0\n", MAPPING, "not a zip archive"),
    (lambda fmu: fmu[: len(fmu) // 2], MAPPING, "not a zip archive"),
    (_corrupt, MAPPING, "corrupt zip archive: member 'binaries/linux64/ToyEngine.so' fails"),
    (lambda fmu: rezip(fmu, _model_exchange_only), MAPPING,
     "no co-simulation interface (model exchange only)"),
    (lambda fmu: rezip(fmu, lambda n, d: None if n.startswith("binaries/linux64/") else (n, d)),
     MAPPING, "no binary for the workers' platform linux64 (the FMU has win64)"),
    (lambda fmu: rezip(fmu, lambda n, d: None if n == "modelDescription.xml" else (n, d)),
     MAPPING, "not a readable FMU"),
    (lambda fmu: fmu, yaml.safe_dump({**GOOD, "inputs": {**GOOD["inputs"], "speed_rad_s": "n"}}),
     "input speed_rad_s: variable 'n' not in the FMU"),
    (lambda fmu: fmu, "inputs: [", "FMU mapping uploaded with the FMU is not valid YAML at line 1"),
])
def test_upload_of_an_unusable_fmu_is_refused_with_the_reason(
        backend: Backend, toy_fmu: bytes, make: Callable[[bytes], bytes], mapping: str,
        reason: str) -> None:
    r = upload(backend, make(toy_fmu), mapping)
    assert r.status_code == 422, r.text
    problems = r.json()["detail"]["problems"]
    assert any(reason in p for p in problems), problems
    assert backend.client.get("/api/fmus", headers=backend.operator).json() == []
    assert list(backend.settings.fmus_dir.glob("*")) == []  # nothing kept, no temp files


def test_upload_over_the_size_limit_is_refused(backend: Backend, toy_fmu: bytes) -> None:
    r = upload(backend, toy_fmu + bytes(2 << 20))
    assert r.status_code == 413, r.text


def _raw_start(b: Backend, args: dict[str, Any]) -> c.RpcReply:
    """A start request as any zenoh client could send it: packed by hand, unchecked."""
    svc = b.client.app.state.services
    data = msgpack.packb({"v": c.VERSION, "args": args, "caller": "mallory"})
    rep: c.RpcReply = svc.link.call_raw(B, "start", data, timeout_s=20.0)
    return rep


def test_start_request_naming_a_path_is_refused(backend: Backend, tmp_path: Path,
                                                toy_fmu: bytes) -> None:
    """Neither the HTTP API nor raw zenoh take a path: the worker loads nothing from one."""
    b = backend
    real_worker(b)
    b.upload_cycle("short8", short_cycle_csv(8))
    planted = tmp_path / "planted.fmu"
    planted.write_bytes(toy_fmu)
    mapping = tmp_path / "m.yaml"
    mapping.write_text(MAPPING)
    r = b.client.post(f"/api/benches/{B}/runs", headers=b.operator,
                      json={"cycle": "short8", "ice_model": "fmu", "fmu_path": str(planted),
                            "fmu_mapping_path": str(mapping)})
    assert r.status_code == 422, r.text
    assert {e["loc"][-1] for e in r.json()["detail"]} == {"fmu_path", "fmu_mapping_path"}
    r = b.client.post(f"/api/benches/{B}/runs", headers=b.operator,
                      json={"cycle": "short8", "ice_model": "fmu", "fmu": str(planted)})
    assert r.status_code == 422 and "fmu" in r.text, r.text
    spec = {"cycle": "nedc", "vehicle": "golf_gte_p2", "ice_model": "fmu",
            "pace": "accelerated", "speed_factor": 4.0}
    rep = _raw_start(b, {"spec": {**spec, "fmu_path": str(planted),
                                  "fmu_mapping_path": str(mapping)}})
    assert not rep.ok and rep.error is not None and rep.error.code is c.ErrorCode.BAD_REQUEST
    assert "fmu_path: unknown field" in rep.error.message, rep.error.message
    # a stored FMU's hash without its bytes: nothing to load
    rep = _raw_start(b, {"spec": {**spec, "fmu": hashlib.sha256(toy_fmu).hexdigest()}})
    assert not rep.ok and rep.error is not None and rep.error.code is c.ErrorCode.BAD_REQUEST
    assert "go together" in rep.error.message, rep.error.message
    assert not (b.worker_data_dir(B) / "fmus").exists()
    assert not list((b.worker_data_dir(B) / "runs").glob("*"))
    assert b.bench(B)["alive"]


def test_tampered_fmu_is_refused(backend: Backend, toy_fmu: bytes) -> None:
    """Bytes that do not hash to the FMU named are refused by the worker before anything is
    written or loaded; a stored file changed on the backend's disk is not sent at all."""
    b = backend
    real_worker(b)
    sha = hashlib.sha256(toy_fmu).hexdigest()
    tampered = _corrupt(toy_fmu)
    rep = _raw_start(b, {"spec": {"cycle": "nedc", "vehicle": "golf_gte_p2",
                                  "ice_model": "fmu", "fmu": sha, "pace": "accelerated",
                                  "speed_factor": 4.0},
                         "fmu_bytes": tampered, "fmu_mapping": MAPPING})
    assert not rep.ok and rep.error is not None and rep.error.code is c.ErrorCode.BAD_REQUEST
    assert f"stored FMU {sha} refused" in rep.error.message, rep.error.message
    assert hashlib.sha256(tampered).hexdigest() in rep.error.message
    # an FMU near the size limit crosses zenoh in one start request all the same
    big = tampered + bytes(c.MAX_FMU_BYTES - len(tampered) - 1024)
    rep = _raw_start(b, {"spec": {"cycle": "nedc", "ice_model": "fmu", "fmu": sha},
                         "fmu_bytes": big, "fmu_mapping": MAPPING})
    assert not rep.ok and rep.error is not None, rep
    assert f"the {len(big)} bytes received hash to" in rep.error.message, rep.error.message
    assert not (b.worker_data_dir(B) / "fmus").exists()
    assert b.bench(B)["alive"]

    assert upload(b, toy_fmu).status_code == 201
    (b.settings.fmus_dir / f"{sha}.fmu").write_bytes(tampered)
    b.upload_cycle("short8", short_cycle_csv(8))
    r = b.client.post(f"/api/benches/{B}/runs", headers=b.operator,
                      json={"cycle": "short8", "ice_model": "fmu", "fmu": sha})
    assert r.status_code == 409 and "changed on the backend's disk" in r.text, r.text
    assert b.client.get("/api/runs", headers=b.viewer).json()["total"] == 0


def test_unknown_stored_fmu_is_404(backend: Backend) -> None:
    b = backend
    b.start_worker(REAL_BENCH)
    r = b.client.post(f"/api/benches/{B}/runs", headers=b.operator,
                      json={"cycle": "nedc", "ice_model": "fmu", "fmu": "0" * 64})
    assert r.status_code == 404 and "no stored FMU" in r.text, r.text


def test_fmi3_co_simulation_is_stored_and_run(backend: Backend, toy_fmu3: bytes) -> None:
    """FMI 3.0 co-simulation: accepted (its Float64 variables fit the mapping), run by a real
    worker (data dir of its own) through fmpy's FMI 3 slot; the worker keeps it by its hash."""
    b = backend
    r = upload(b, toy_fmu3, MAPPING3, name=None)
    assert r.status_code == 201, r.text
    item = r.json()
    assert (item["fmi_version"], item["name"]) == ("3.0", "ToyEngine3")
    wrong = MAPPING3.replace("trq_req", "time")  # an independent variable, not an input
    problems = upload(b, toy_fmu3, wrong).json()["detail"]["problems"]
    assert any("'time' has causality 'independent', needs 'input'" in p for p in problems)
    real_worker(b)
    b.upload_cycle("short8", short_cycle_csv(8))
    r = b.client.post(f"/api/benches/{B}/runs", headers=b.operator,
                      json={"cycle": "short8", "vehicle": "golf_gte_p2", "ice_model": "fmu",
                            "fmu": item["sha256"], "pace": "accelerated", "speed_factor": 4.0})
    assert r.status_code == 201, r.text
    run_id = r.json()["id"]
    try:
        run = wait_for(lambda: (d := b.client.get(f"/api/runs/{run_id}",
                                                  headers=b.viewer).json())
                       ["status"] == "finished" and d["results"] and d, 90.0, "run finished")
    except AssertionError:
        raise AssertionError(b.worker_log.read_text(errors="replace")) from None
    assert run["results"]["fmu_step"]["steps"] > 1000
    copy = b.worker_data_dir(B) / "fmus" / f"{item['sha256']}.fmu"
    assert copy.read_bytes() == toy_fmu3


def test_run_with_a_stored_fmu_on_a_worker_with_a_private_disk(tmp_path: Path,
                                                               toy_fmu: bytes) -> None:
    """End to end: upload, start by hash, the worker (its data dir a tmpfs in its own mount
    namespace, which the backend cannot see) keeps its copy by the hash and runs it."""
    from tests.backend.test_no_shared_disk import PrivateWorker

    pytest.importorskip("tests.backend.test_no_shared_disk")
    zport = free_port()
    settings = make_settings(tmp_path / "backend", zport, rpc_timeout_s=10.0)
    worker = PrivateWorker(tmp_path, zport,
                           credentials_dir(settings) / zenoh_auth.worker_identity(B))
    try:
        with TestClient(create_app(settings)) as client:
            b = Backend(client, settings, zport)
            try:
                wait_for(lambda: b.bench(B).get("alive"), 150.0, "private worker alive", 0.1)
            except AssertionError:
                raise AssertionError(worker.log.read_text(errors="replace")) from None
            r = upload(b, toy_fmu)
            assert r.status_code == 201, r.text
            sha = r.json()["sha256"]
            b.upload_cycle("short8", short_cycle_csv(8))
            r = client.post(f"/api/benches/{B}/runs", headers=b.operator,
                            json={"cycle": "short8", "vehicle": "golf_gte_p2",
                                  "ice_model": "fmu", "fmu": sha, "pace": "accelerated",
                                  "speed_factor": 4.0})
            assert r.status_code == 201, r.text
            run_id = r.json()["id"]
            assert r.json()["spec"]["fmu"] == sha
            try:
                run = wait_for(lambda: (d := client.get(f"/api/runs/{run_id}",
                                                        headers=b.viewer).json())
                               ["status"] == "finished" and d["results"] and d, 90.0,
                               "run finished and copied")
            except AssertionError:
                raise AssertionError(worker.log.read_text(errors="replace")) from None
            assert run["results"]["fmu_step"]["steps"] > 1000  # the FMU ICE was stepped
            assert list(worker.data_dir.iterdir()) == []  # nothing of the worker's here
            assert hashlib.sha256(worker.read(f"fmus/{sha}.fmu")).hexdigest() == sha
    finally:
        worker.stop()


@pytest.mark.parametrize(("args", "text"), [
    ({"fmu_bytes": "PK..."}, "args.fmu_bytes: expected bytes, got str"),
    ({"fmu_bytes": bytes(c.MAX_FMU_BYTES + 1)}, f"more than {c.MAX_FMU_BYTES} bytes"),
    ({"fmu_mapping": "inputs: {}"}, "spec.fmu, fmu_bytes and fmu_mapping go together"),
    ({"fmu_bytes": b"PK", "fmu_mapping": "x" * (c.MAX_FMU_MAPPING_BYTES + 1)},
     f"fmu_mapping: more than {c.MAX_FMU_MAPPING_BYTES} bytes"),
])
def test_start_args_carry_an_fmu_only_as_checked_content(args: dict[str, Any],
                                                         text: str) -> None:
    spec = {"cycle": "nedc", "ice_model": "fmu", "fmu": "0" * 64}
    if "fmu_bytes" not in args:
        spec.pop("fmu")
    with pytest.raises(c.ContractError, match=text.replace(".", r"\.")):
        c.make_request("start", {"spec": spec, **args})


def test_worker_copy_changed_on_its_disk_is_replaced(tmp_path: Path, toy_fmu: bytes) -> None:
    """The worker's copy is hashed before each use: a changed one is written again from the
    request's checked bytes, never loaded."""
    from realtime_worker.runtime.fmu_cache import stored_fmu

    sha = hashlib.sha256(toy_fmu).hexdigest()
    req = c.make_request("start", {"spec": {"cycle": "nedc", "ice_model": "fmu", "fmu": sha},
                                   "fmu_bytes": toy_fmu, "fmu_mapping": MAPPING})
    assert isinstance(req.args, c.StartArgs)
    got = stored_fmu(req.args, tmp_path)
    assert got is not None and got.path == tmp_path / f"{sha}.fmu"
    assert got.mapping_yaml == MAPPING and got.path.read_bytes() == toy_fmu
    got.path.write_bytes(_corrupt(toy_fmu))
    assert stored_fmu(req.args, tmp_path) == got and got.path.read_bytes() == toy_fmu
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{sha}.fmu"]  # no temp files
